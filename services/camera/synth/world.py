"""The scene as geometry: road height field, curbs, wall lines, backdrop and object primitives, and
the nearest-hit ray cast against all of them.

Everything is in the road frame of :mod:`services.camera.synth.scene` (x right, y up, z forward,
metres). Ray directions are camera rays with camera-z component 1, so a hit's ``t`` is its depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.camera.synth import intersect as ix
from services.camera.synth.scene import ObstacleSpec, PropSpec, SceneSpec, WallSpec
from services.camera.synth.texture import value2

# hit kinds
SKY, ROAD, RAISED, CURB, WALL, BACKDROP = 0, 1, 2, 3, 4, 5
PRIM0 = 100  # kind PRIM0 + i: primitive i


@dataclass
class Material:
    color: tuple[float, float, float]
    texture: float = 0.2  # relative contrast of 3-D noise
    pattern: str = ""  # "", crate, cone, wood, tyre, glass, foliage
    seed: int = 0


@dataclass
class Prim:
    shape: str  # box | cyl | sphere | cone
    center: np.ndarray  # (3,) road frame
    R: np.ndarray  # (3, 3) local -> road, columns are the local axes
    dims: tuple  # box: half extents; cyl/cone: (radius, half height); sphere: (radius,)
    material: Material
    owner: int = -1  # obstacle index, -1 for background things

    @property
    def extents(self) -> np.ndarray:
        if self.shape == "box":
            return np.asarray(self.dims, dtype=np.float64)
        if self.shape == "sphere":
            return np.full(3, self.dims[0])
        r, hh = self.dims
        return np.array([r, hh, r])

    def corners(self) -> np.ndarray:
        e = self.extents
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        return self.center + (signs * e) @ self.R.T

    def hit(self, o: np.ndarray, d: np.ndarray):
        """o: (3,) or (..., 3), d: (..., 3) in the road frame -> t (...), road-frame normal (..., 3)."""
        ol = (o - self.center) @ self.R
        dl = d @ self.R
        if self.shape == "box":
            t, n = ix.box(np.broadcast_to(ol, dl.shape), dl, self.dims)
        elif self.shape == "cyl":
            t, n = ix.cylinder(np.broadcast_to(ol, dl.shape), dl, *self.dims)
        elif self.shape == "sphere":
            t, n = ix.sphere(np.broadcast_to(ol, dl.shape), dl, self.dims[0])
        else:
            t, n = ix.cone(np.broadcast_to(ol, dl.shape), dl, *self.dims)
        return t, n @ self.R.T


def rot_y(psi: float) -> np.ndarray:
    """Rotation about the up axis; psi > 0 turns forward (z) toward the right (x)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def axis_frame(a) -> np.ndarray:
    """A rotation whose local y axis is the unit vector ``a``."""
    a = np.asarray(a, dtype=np.float64)
    a = a / np.linalg.norm(a)
    h = np.array([0.0, 1.0, 0.0]) if abs(a[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(h, a)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, a, np.cross(e1, a)])


@dataclass
class WallLine:
    side: int
    lateral_m: float
    walls: list[WallSpec]
    index: list[int]  # index of each wall in SceneSpec.walls
    z0: np.ndarray = field(init=False)
    z1: np.ndarray = field(init=False)
    top: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        order = np.argsort([w.z0_m for w in self.walls])
        self.walls = [self.walls[i] for i in order]
        self.index = [self.index[i] for i in order]
        self.z0 = np.array([w.z0_m for w in self.walls])
        self.z1 = np.array([w.z1_m for w in self.walls])
        self.top = np.array([w.height_m for w in self.walls])
        self.kinds = np.array([{"facade": 0, "hedge": 1, "fence": 2}[w.kind] for w in self.walls])


class World:
    """Scene geometry, built once per frame and shared by both cameras."""

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        road = spec.road
        self.segments = road.profile.segments()
        self.curve = road.curve_per_m
        self.left, self.right, self.hc = road.left_m, road.right_m, road.curb_height_m
        groups: dict[tuple[int, float], list[int]] = {}
        for i, w in enumerate(spec.walls):
            groups.setdefault((w.side, round(w.lateral_m, 6)), []).append(i)
        self.lines = [WallLine(side, lat, [spec.walls[i] for i in idx], idx) for (side, lat), idx in groups.items()]
        self.prims: list[Prim] = []
        for k, ob in enumerate(spec.obstacles):
            self.prims += obstacle_prims(ob, k, self, spec.seed)
        for k, pr in enumerate(spec.props):
            self.prims += prop_prims(pr, self, spec.seed + 7919 * (k + 1))
        e, a = spec.light.sun_elevation_rad, spec.light.sun_azimuth_rad
        self.sun = np.array([np.cos(e) * np.sin(a), np.sin(e), np.cos(e) * np.cos(a)])

    # --- road geometry -------------------------------------------------------------------------
    def height(self, z):
        return self.spec.road.profile.height(z)

    def slope(self, z):
        return self.spec.road.profile.slope(z)

    def xc(self, z):
        """Lateral offset of the camera's path at forward distance z."""
        return 0.5 * self.curve * np.asarray(z) ** 2

    def lateral(self, x, z):
        return x - self.xc(z)

    def on_road(self, s):
        return (s >= -self.left) & (s <= self.right)

    def beyond_kerb(self, s):
        """Distance (m) of lateral position ``s`` past the nearer kerb line (the kerbside surfaces' coordinate)."""
        return np.where(s > 0, s - self.right, -self.left - s)

    def ground_point(self, distance_m: float, lateral_m: float, raised: bool = False) -> np.ndarray:
        z = float(distance_m)
        y = float(self.height(z)) + (self.hc if raised else 0.0)
        return np.array([float(self.xc(z)) + lateral_m, y, z])

    def heading(self, z: float) -> float:
        return float(np.arctan(self.curve * z))

    # --- casting -------------------------------------------------------------------------------
    def _ground(self, o, dx, dy, dz, offset: float, on_road_wanted: bool):
        best = np.full(dx.shape, np.inf)
        for z0, z1, a, b, c in self.segments:
            A = a * dz * dz
            B = 2 * a * o[2] * dz + b * dz - dy
            C = a * o[2] ** 2 + b * o[2] + c + offset - o[1]
            r1, r2 = ix.quadratic_roots(np.broadcast_to(A, dx.shape), B, C)

            def valid(t, z0=z0, z1=z1):
                z = o[2] + t * dz
                s = self.lateral(o[0] + t * dx, z)
                ok = (z >= z0) & (z < z1) & (z > 0)
                return ok & (self.on_road(s) == on_road_wanted)

            best = np.minimum(best, ix.nearest_valid((r1, r2), valid))
        return best

    def _side_surface(self, o, dx, dy, dz, s0: float):
        """Roots of lateral(x(t), z(t)) = s0 (a vertical surface following the road's curve)."""
        k = self.curve
        A = np.broadcast_to(-0.5 * k * dz * dz, dx.shape)
        B = dx - k * o[2] * dz
        C = o[0] - 0.5 * k * o[2] ** 2 - s0
        return ix.quadratic_roots(A, B, np.broadcast_to(C, dx.shape))

    def _curb(self, o, dx, dy, dz, s0: float):
        def valid(t):
            z = o[2] + t * dz
            y = o[1] + t * dy - self.height(z)
            return (z > 0) & (y >= 0) & (y <= self.hc)

        return ix.nearest_valid(self._side_surface(o, dx, dy, dz, s0), valid)

    def wall_at(self, line: WallLine, z, y_rel):
        """Which wall of the line (index into line.walls, -1 none) is solid at (z, height over sidewalk)."""
        k = np.searchsorted(line.z0, z, side="right") - 1
        kk = np.clip(k, 0, len(line.walls) - 1)
        ok = (k >= 0) & (z < line.z1[kk]) & (y_rel >= 0)
        top = line.top[kk]
        kind = line.kinds[kk]
        seed = self.spec.seed + 31 * (kk + 1)
        # hedges: ragged top; fences: bars and rails with gaps (see-through)
        hedge_top = top * (0.85 + 0.3 * value2(z, np.zeros_like(z), 0.7, self.spec.seed + 5))
        ok &= np.where(kind == 1, y_rel <= hedge_top, y_rel <= top)
        bars = np.mod(z + 0.02 * seed, 0.14) < 0.035
        rails = (np.abs(y_rel - 0.12) < 0.04) | (np.abs(y_rel - (top - 0.06)) < 0.04)
        posts = np.mod(z, 2.5) < 0.08
        ok &= np.where(kind == 2, bars | rails | posts, True)
        return np.where(ok, kk, -1)

    def _wall(self, o, dx, dy, dz, line: WallLine, t_best):
        """Nearest hit on one wall line closer than t_best; only candidate rays are evaluated."""
        s0 = line.side * line.lateral_m
        sub = np.full(dx.shape, -1, dtype=np.int32)
        best = np.full(dx.shape, np.inf)
        top = float(line.top.max()) * 1.2
        for r in self._side_surface(o, dx, dy, dz, s0):
            with np.errstate(invalid="ignore"):
                good = (r > ix.EPS_T) & (r < np.minimum(best, t_best))
            idx = np.flatnonzero(good)
            if idx.size == 0:
                continue
            rr = r.ravel()[idx]
            z = o[2] + rr * dz.ravel()[idx]
            y_rel = o[1] + rr * dy.ravel()[idx] - self.height(z) - self.hc
            pre = (z > 0) & (y_rel >= 0) & (y_rel <= top) & (z >= line.z0[0]) & (z < line.z1.max())
            idx, rr, z, y_rel = idx[pre], rr[pre], z[pre], y_rel[pre]
            k = self.wall_at(line, z, y_rel)
            hit = k >= 0
            best.ravel()[idx[hit]] = rr[hit]
            sub.ravel()[idx[hit]] = np.asarray(line.index)[k[hit]]
        return best, sub

    def _backdrop(self, o, dx, dy, dz):
        zb = self.spec.backdrop_m
        with np.errstate(divide="ignore"):
            t = (zb - o[2]) / dz
        x = o[0] + t * dx
        y = o[1] + t * dy
        top = float(self.height(zb)) + self.spec.backdrop_height_m * (
            0.4 + 0.9 * value2(x, np.zeros_like(x), 60.0, self.spec.seed + 3) + 0.25 * value2(x, x, 7.0, self.spec.seed + 4))
        return np.where((dz > 0) & (t > 0) & (y <= top), t, np.inf)

    def cast(self, o: np.ndarray, dx, dy, dz, project=None):
        """Nearest hit of rays o + t·(dx, dy, dz) (arrays (h, w)).

        ``project(points (N,3)) -> (u_index, v_index)`` maps road points to ray-grid indices; with it
        each primitive is only tested inside its projected box.
        Returns t (h, w) float64 (inf = sky), kind (h, w) int16, sub (h, w) int32 (wall index), and
        primitive normals (h, w, 3) float32.
        """
        shape = dx.shape
        t = np.full(shape, np.inf)
        kind = np.zeros(shape, np.int16)
        sub = np.full(shape, -1, np.int32)
        normal = np.zeros(shape + (3,), np.float32)

        def take(cand, k, s=None):
            nonlocal t
            m = cand < t
            t = np.where(m, cand, t)
            kind[m] = k
            if s is not None:
                sub[m] = s[m]

        take(self._backdrop(o, dx, dy, dz), BACKDROP)
        take(self._ground(o, dx, dy, dz, 0.0, True), ROAD)
        take(self._ground(o, dx, dy, dz, self.hc, False), RAISED)
        for s0 in (-self.left, self.right):
            take(self._curb(o, dx, dy, dz, s0), CURB)
        for line in self.lines:
            cand, s = self._wall(o, dx, dy, dz, line, t)
            take(cand, WALL, s)
        for i, p in enumerate(self.prims):
            if project is None:
                win = (slice(None), slice(None))
            else:
                win = project(p.corners())
                if win is None:
                    continue
            d = np.stack([dx[win], dy[win], dz[win]], -1)
            cand, n = p.hit(o, d)
            m = cand < t[win]
            if not m.any():
                continue
            tw, kw, nw = t[win], kind[win], normal[win]
            tw[m] = cand[m]
            kw[m] = PRIM0 + i
            nw[m] = n[m]
        return t, kind, sub, normal

    def shadow_of_prims(self, p: np.ndarray, sun: np.ndarray) -> np.ndarray:
        """1 where the sun is visible from road points p (N, 3), 0 where a primitive blocks it."""
        lit = np.ones(len(p), np.float32)
        tan_e = max(np.tan(self.spec.light.sun_elevation_rad), 0.05)
        for prim in self.prims:
            c = prim.corners()
            top = c[:, 1].max()
            radius = np.linalg.norm(prim.extents)
            reach = radius + np.maximum(top - p[:, 1], 0) / tan_e
            cand = (p[:, 1] < top) & ((p[:, 0] - prim.center[0]) ** 2 + (p[:, 2] - prim.center[2]) ** 2 <= reach ** 2)
            idx = np.flatnonzero(cand & (lit > 0))
            if idx.size == 0:
                continue
            t, _ = prim.hit(p[idx], np.broadcast_to(sun, (idx.size, 3)))
            lit[idx[np.isfinite(t)]] = 0.0
        return lit

    def shadow_of_walls(self, p: np.ndarray, sun: np.ndarray) -> np.ndarray:
        """Sun visibility at p (N, 3) against the wall lines (the road's curve is neglected here)."""
        lit = np.ones(len(p), np.float32)
        if abs(sun[0]) < 1e-6:
            return lit
        s_p = self.lateral(p[:, 0], p[:, 2])
        for line in self.lines:
            t = (line.side * line.lateral_m - s_p) / sun[0]
            y = p[:, 1] + t * sun[1]
            idx = np.flatnonzero((t > 1e-3) & (y - self.hc < float(line.top.max()) * 1.2 + 5.0))
            if idx.size == 0:
                continue
            z = p[idx, 2] + t[idx] * sun[2]
            y_rel = y[idx] - self.height(z) - self.hc
            k = self.wall_at(line, z, y_rel)
            lit[idx[k >= 0]] = 0.0
        return lit


def _mat(color, texture=0.2, pattern="", seed=0) -> Material:
    return Material(tuple(float(c) for c in color), float(texture), pattern, int(seed))


def obstacle_prims(ob: ObstacleSpec, k: int, world: World, seed: int) -> list[Prim]:
    """The primitive of obstacle ``k`` standing on the road at its distance."""
    base = world.ground_point(ob.distance_m, ob.lateral_m)
    # sink the base a little so that on a sloped road no gap opens under the downhill edge
    sink = 0.005 + abs(float(world.slope(ob.distance_m))) * max(ob.depth_m, ob.width_m) / 2
    base[1] -= sink
    yaw = ob.yaw_rad + world.heading(ob.distance_m)
    R = rot_y(yaw)
    mat = _mat(ob.color, ob.texture, "", seed + 1009 * (k + 1))
    w, h, d = ob.width_m, ob.height_m + sink, ob.depth_m
    up = np.array([0.0, 1.0, 0.0])
    if ob.shape in ("box", "crate"):
        mat.pattern = "crate" if ob.shape == "crate" else ""
        return [Prim("box", base + up * h / 2, R, (w / 2, h / 2, d / 2), mat, k)]
    if ob.shape == "timber":
        mat.pattern = "wood"
        r = ob.height_m / 2
        return [Prim("cyl", base + up * (r + sink), axis_frame(R[:, 0]), (r, w / 2), mat, k)]
    if ob.shape == "tyre":
        mat.pattern = "tyre"
        r = ob.height_m / 2
        return [Prim("cyl", base + up * (r + sink), axis_frame(R[:, 0]), (r, d / 2), mat, k)]
    if ob.shape in ("tyre_flat", "cap", "bin"):
        mat.pattern = "tyre" if ob.shape == "tyre_flat" else ""
        return [Prim("cyl", base + up * h / 2, R, (w / 2, h / 2), mat, k)]
    if ob.shape == "cone":
        mat.pattern = "cone"
        return [Prim("cone", base + up * h / 2, R, (w / 2, h / 2), mat, k)]
    if ob.shape == "ball":
        r = ob.height_m / 2
        return [Prim("sphere", base + up * (r + sink), R, (r,), mat, k)]
    raise ValueError(f"unknown obstacle shape {ob.shape!r}")


def prop_prims(pr: PropSpec, world: World, seed: int) -> list[Prim]:
    """Background things: parked cars, pedestrians, poles, trees; label 0."""
    raised = not world.on_road(pr.lateral_m)
    base = world.ground_point(pr.distance_m, pr.lateral_m, raised=bool(raised))
    R = rot_y(pr.yaw_rad + world.heading(pr.distance_m))
    g = pr.scale

    def at(local):
        return base + R @ (np.asarray(local, dtype=np.float64) * g)

    def box(local, half, mat):
        return Prim("box", at(local), R, tuple(np.asarray(half) * g), mat)

    if pr.kind == "car":
        body = _mat(pr.color, 0.05, "", seed)
        glass = _mat((0.05, 0.06, 0.08), 0.05, "glass", seed + 1)
        tyre = _mat((0.04, 0.04, 0.04), 0.1, "tyre", seed + 2)
        lamp = _mat((0.6, 0.05, 0.04), 0.02, "", seed + 3)
        out = [box((0, 0.62, 0), (0.9, 0.36, 2.15), body), box((0, 1.23, -0.25), (0.8, 0.26, 1.15), glass)]
        for sx in (-0.7, 0.7):  # rear lights, a little proud of the body
            out.append(box((sx, 0.8, -2.16), (0.12, 0.06, 0.02), lamp))
        wheel_axis = axis_frame(R[:, 0])
        for sx in (-0.82, 0.82):
            for sz in (-1.35, 1.35):
                out.append(Prim("cyl", at((sx, 0.32, sz)), wheel_axis, (0.32 * g, 0.11 * g), tyre))
        return out
    if pr.kind == "pedestrian":
        legs = _mat(tuple(c * 0.5 for c in pr.color), 0.15, "", seed)
        torso = _mat(pr.color, 0.2, "", seed + 1)
        skin = _mat((0.62, 0.47, 0.38), 0.05, "", seed + 2)
        return [Prim("cyl", at((-0.09, 0.43, 0)), R, (0.075 * g, 0.43 * g), legs),
                Prim("cyl", at((0.09, 0.43, 0)), R, (0.075 * g, 0.43 * g), legs),
                box((0, 1.15, 0), (0.22, 0.3, 0.13), torso),
                Prim("sphere", at((0, 1.6, 0)), R, (0.11 * g,), skin)]
    if pr.kind == "pole":
        metal = _mat(pr.color, 0.1, "", seed)
        sign = _mat((0.8, 0.8, 0.82), 0.05, "", seed + 1)
        return [Prim("cyl", at((0, 2.2, 0)), R, (0.05 * g, 2.2 * g), metal),
                box((0, 4.2, 0), (0.3, 0.3, 0.02), sign)]
    if pr.kind == "tree":
        bark = _mat((0.2, 0.15, 0.1), 0.3, "", seed)
        crown = _mat(pr.color, 0.6, "foliage", seed + 1)
        return [Prim("cyl", at((0, 1.5, 0)), R, (0.15 * g, 1.5 * g), bark),
                Prim("sphere", at((0, 4.0, 0)), R, (1.8 * g,), crown)]
    raise ValueError(f"unknown prop kind {pr.kind!r}")
