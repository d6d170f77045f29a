"""Surface appearance: albedo of every hit from world-anchored procedural textures, flat road
decorations (paint, text, repairs, manholes, wet spots), flat cast shadows, and Lambert lighting.

All functions work on flat arrays of hit points ``p`` (N, 3) in the road frame with a pixel
footprint ``f`` (N,) in metres; nothing depends on which camera looks, so both views agree.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from services.camera.synth import texture as tx
from services.camera.synth.world import BACKDROP, CURB, PRIM0, RAISED, ROAD, SKY, WALL, World


def _rgb(c) -> np.ndarray:
    return np.asarray(c, dtype=np.float32)


def _local(world: World, p: np.ndarray, distance_m: float, lateral_m: float, yaw: float):
    """Coordinates (a across, b along) of road points in a flat thing's own frame."""
    s = world.lateral(p[:, 0], p[:, 2]) - lateral_m
    z = p[:, 2] - distance_m
    c, sn = np.cos(yaw), np.sin(yaw)
    return (c * s - sn * z).astype(np.float32), (sn * s + c * z).astype(np.float32)


@functools.lru_cache(maxsize=64)
def _glyph_mask(kind: str, text: str) -> np.ndarray:
    """A float mask (rows along the road, row 0 farthest; cols across) for text and arrows."""
    if kind == "arrow":
        m = np.zeros((256, 64), np.uint8)
        cv2.rectangle(m, (24, 90), (40, 255), 255, -1)
        cv2.fillPoly(m, [np.array([[4, 100], [32, 0], [60, 100]], np.int32)], 255)
    else:
        n = max(len(text), 1)
        canvas = np.zeros((60, 40 * n), np.uint8)
        cv2.putText(canvas, text, (2, 52), cv2.FONT_HERSHEY_SIMPLEX, 1.9, 255, 6, cv2.LINE_AA)
        m = cv2.resize(canvas, (32 * n, 256), interpolation=cv2.INTER_LINEAR)
    return m.astype(np.float32) / 255.0


def _sample_mask(mask: np.ndarray, a, b, width: float, length: float) -> np.ndarray:
    rows, cols = mask.shape
    fr = (length / 2 - b) / length * rows - 0.5
    fc = (a + width / 2) / width * cols - 0.5
    inside = (fr > -0.5) & (fr < rows - 0.5) & (fc > -0.5) & (fc < cols - 0.5)
    r0 = np.clip(np.floor(fr), 0, rows - 2).astype(np.int64)
    c0 = np.clip(np.floor(fc), 0, cols - 2).astype(np.int64)
    wr = np.clip(fr - r0, 0, 1)
    wc = np.clip(fc - c0, 0, 1)
    top = mask[r0, c0] * (1 - wc) + mask[r0, c0 + 1] * wc
    bot = mask[r0 + 1, c0] * (1 - wc) + mask[r0 + 1, c0 + 1] * wc
    return np.where(inside, top * (1 - wr) + bot * wr, 0.0).astype(np.float32)


def _ellipse_coverage(a, b, half_w, half_l, f, wobble=None):
    rho = np.sqrt((a / half_w) ** 2 + (b / half_l) ** 2)
    if wobble is not None:
        rho = rho + wobble
    edge = f / max(min(half_w, half_l), 1e-3)
    return np.clip((1 - rho) / np.maximum(edge, 1e-6) + 0.5, 0, 1).astype(np.float32)


def asphalt_albedo(world: World, p: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Style A road surface: asphalt grain, repairs and wheel tracks; (albedo (N, 3), paint wear (N,))."""
    road = world.spec.road
    seed = world.spec.seed
    x, z = p[:, 0], p[:, 2]
    s = world.lateral(x, z)
    grain = tx.fbm2(x, z, f, seed + 11, finest=0.006, coarsest=0.2, gain=0.85)
    blotch = tx.fbm2(x, z, f, seed + 12, finest=0.4, coarsest=12.0, gain=0.7)
    shade = 1.0 + road.grain * 2.0 * grain + road.blotch * 2.0 * blotch
    lanes_c = [0.0] + ([-3.5] if road.left_m > 5.0 else [])
    track = np.zeros_like(s, dtype=np.float32)
    for c in lanes_c:
        for w in (-0.8, 0.8):
            track = np.maximum(track, np.exp(-((s - c - w) / 0.3) ** 2).astype(np.float32))
    shade *= 1.0 - road.tracks * track
    alb = _rgb(road.asphalt)[None, :] * shade[:, None].astype(np.float32)
    return alb, tx.fbm2(x, z, f, seed + 13, finest=0.01, coarsest=0.3)


def road_albedo(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The style's road surface, then repairs, wet spots, lane lines and every MarkingSpec; (N, 3)."""
    alb, fine = style_of(world).road(world, p, f)
    # repairs and wet spots change the surface itself, paint goes on top
    _surface_changes(world, p, f, alb)

    def paint(idx, cov, color):
        worn = np.clip(0.9 + 0.6 * fine[idx], 0.5, 1.1)[:, None]
        alb[idx] = alb[idx] * (1 - cov[:, None]) + _rgb(color)[None, :] * worn * cov[:, None]

    _lane_lines(world, p, f, paint)
    _painted_markings(world, p, f, alb, paint)
    return alb


def _surface_changes(world: World, p: np.ndarray, f: np.ndarray, alb: np.ndarray) -> None:
    """Patches (repaired asphalt) and wet spots blended into ``alb`` in place."""
    road, seed = world.spec.road, world.spec.seed
    x, z = p[:, 0], p[:, 2]
    for i, m in enumerate(world.spec.markings):
        if m.kind not in ("patch", "wet"):
            continue
        a, b = _local(world, p, m.distance_m, m.lateral_m, m.yaw_rad)
        near = (np.abs(a) < m.width_m) & (np.abs(b) < m.length_m)
        if not near.any():
            continue
        idx = np.flatnonzero(near)
        wob = 0.35 * (tx.value2(x[idx], z[idx], 0.3 * min(m.width_m, m.length_m) + 0.05, seed + 50 + i) - 0.5)
        cov = _ellipse_coverage(a[idx], b[idx], m.width_m / 2, m.length_m / 2, f[idx], wob) if m.kind == "wet" else \
            tx.box_coverage(a[idx], m.width_m / 2, f[idx]) * tx.box_coverage(b[idx], m.length_m / 2, f[idx])
        if m.kind == "patch":
            tone = 0.65 + 0.7 * tx.value2(np.array([i * 1.0]), np.array([0.0]), 1.0, seed + 77)[0]
            g2 = tx.fbm2(x[idx], z[idx], f[idx], seed + 60 + i, finest=0.01, coarsest=0.3)
            new = _rgb(road.asphalt)[None, :] * (tone * (1 + 0.5 * g2))[:, None]
        else:  # water darkens the surface and fills the grain
            new = alb[idx] * 0.45 + _rgb(road.asphalt)[None, :] * 0.12
        alb[idx] = alb[idx] * (1 - cov[:, None]) + new * cov[:, None]


def _lane_lines(world: World, p: np.ndarray, f: np.ndarray, paint) -> None:
    """The road's lane lines (solid or dashed) painted through ``paint(idx, coverage, colour)``."""
    s, z = world.lateral(p[:, 0], p[:, 2]), p[:, 2]
    for ln in world.spec.road.lanes:
        near = np.abs(s - ln.lateral_m) < ln.width_m + 2 * f
        idx = np.flatnonzero(near)
        if idx.size == 0:
            continue
        cov = tx.box_coverage((s[idx] - ln.lateral_m).astype(np.float32), ln.width_m / 2, f[idx])
        if ln.gap_m > 0:
            cov = cov * tx.periodic_coverage(z[idx] - ln.phase_m, ln.dash_m, ln.dash_m + ln.gap_m, f[idx])
        paint(idx, cov * 0.95, ln.color)


def _painted_markings(world: World, p: np.ndarray, f: np.ndarray, alb: np.ndarray, paint) -> None:
    """Rectangles, zebras, text, arrows (painted) and manhole covers (iron, into ``alb``)."""
    for m in world.spec.markings:
        if m.kind in ("patch", "wet"):
            continue
        a, b = _local(world, p, m.distance_m, m.lateral_m, m.yaw_rad)
        near = (np.abs(a) < m.width_m / 2 + 2 * f) & (np.abs(b) < m.length_m / 2 + 2 * f)
        idx = np.flatnonzero(near)
        if idx.size == 0:
            continue
        a, b, fi = a[idx], b[idx], f[idx]
        if m.kind == "rect":
            paint(idx, tx.box_coverage(a, m.width_m / 2, fi) * tx.box_coverage(b, m.length_m / 2, fi), m.color)
        elif m.kind == "zebra":
            stripes = tx.periodic_coverage(a + m.width_m / 2, 0.5, 1.0, fi)
            paint(idx, stripes * tx.box_coverage(b, m.length_m / 2, fi) * tx.box_coverage(a, m.width_m / 2, fi), m.color)
        elif m.kind in ("text", "arrow"):
            paint(idx, _sample_mask(_glyph_mask(m.kind, m.text), a, b, m.width_m, m.length_m), m.color)
        elif m.kind == "manhole":
            r = m.width_m / 2
            rho = np.sqrt(a * a + b * b)
            cov = np.clip((r - rho) / np.maximum(fi, 1e-4) + 0.5, 0, 1)
            grid = 1.0 - 0.5 * tx.periodic_coverage(a + 0.013, 0.025, 0.08, fi) * tx.periodic_coverage(b, 0.025, 0.08, fi)
            ring = 1.0 - 0.5 * np.clip(1.0 - np.abs(rho - 0.9 * r) / np.maximum(0.02, fi), 0, 1)
            iron = np.array([0.13, 0.12, 0.11], np.float32)[None, :] * (grid * ring)[:, None]
            alb[idx] = alb[idx] * (1 - cov[:, None]) + iron * cov[:, None]


def flat_shadow(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Sun visibility factor (N,) from the ShadowSpecs (out-of-view casters) on the ground."""
    out = np.ones(len(p), np.float32)
    for i, sh in enumerate(world.spec.shadows):
        a, b = _local(world, p, sh.distance_m, sh.lateral_m, sh.yaw_rad)
        near = (np.abs(a) < sh.width_m + 2 * f) & (np.abs(b) < sh.length_m + 2 * f)
        idx = np.flatnonzero(near)
        if idx.size == 0:
            continue
        a, b, fi = a[idx], b[idx], f[idx] + 0.02  # penumbra: shadows have soft edges
        if sh.shape == "rect":
            cov = tx.box_coverage(a, sh.width_m / 2, fi) * tx.box_coverage(b, sh.length_m / 2, fi)
        elif sh.shape == "ellipse":
            cov = _ellipse_coverage(a, b, sh.width_m / 2, sh.length_m / 2, fi)
        else:  # a tree crown: ragged blob with holes
            pts = p[idx]
            wob = 0.6 * (tx.value2(pts[:, 0], pts[:, 2], 0.35, world.spec.seed + 90 + i) - 0.5)
            cov = _ellipse_coverage(a, b, sh.width_m / 2, sh.length_m / 2, fi, wob)
            holes = tx.value2(pts[:, 0], pts[:, 2], 0.12, world.spec.seed + 91 + i)
            cov = cov * np.clip((0.8 - holes) * 4, 0, 1)
        out[idx] *= 1.0 - sh.darkness * cov
    return out


def sky_radiance(world: World, dx, dy, dz) -> np.ndarray:
    """Radiance of the sky in direction d (flat arrays); depends only on direction."""
    light = world.spec.light
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    elev = np.clip(dy / n, -0.1, 1.0)
    w = np.clip(elev * 3.0, 0, 1).astype(np.float32)[:, None]
    base = _rgb(light.sky_horizon)[None, :] * (1 - w) + _rgb(light.sky_top)[None, :] * w
    if light.clouds > 0:
        cx, cz = dx / np.maximum(dy, 0.02), dz / np.maximum(dy, 0.02)
        c = tx.value2(cx, cz, 2.0, world.spec.seed + 17) * 0.6 + tx.value2(cx, cz, 0.6, world.spec.seed + 18) * 0.4
        c = np.clip((c - (1 - light.clouds)) * 3, 0, 1).astype(np.float32)[:, None]
        base = base * (1 - c) + np.float32(0.92) * c
    return base * np.float32(1.15)


def prim_albedo(world: World, i: int, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    prim = world.prims[i]
    m = prim.material
    n3 = tx.fbm3(p[:, 0], p[:, 1], p[:, 2], f, m.seed, finest=0.005, coarsest=0.2)
    shade = 1.0 + m.texture * 2.5 * n3
    loc = (p - prim.center) @ prim.R
    if m.pattern == "crate":  # slats with dark gaps
        shade *= 1.0 - 0.6 * tx.periodic_coverage(loc[:, 1] + 1.0, 0.012, 0.06, f)
    elif m.pattern == "wood":  # grain along the log's axis
        shade *= 1.0 + 0.25 * (tx.value3(loc[:, 1] * 0.05, loc[:, 0], loc[:, 2], 0.01, m.seed + 3) - 0.5)
    elif m.pattern == "cone":  # white reflective band
        hh = prim.dims[1]
        band = tx.box_coverage((loc[:, 1] - 0.1 * hh).astype(np.float32), 0.18 * hh, f)
        alb = _rgb(m.color)[None, :] * shade[:, None]
        return alb * (1 - band[:, None]) + np.float32(0.9) * band[:, None]
    elif m.pattern == "tyre":  # tread grooves
        shade *= 1.0 - 0.5 * tx.periodic_coverage(np.arctan2(loc[:, 0], loc[:, 2]) * prim.dims[0], 0.01, 0.035, f)
    elif m.pattern == "foliage":
        shade *= 0.6 + 0.8 * tx.value3(p[:, 0], p[:, 1], p[:, 2], 0.15, m.seed + 5)
    return _rgb(m.color)[None, :] * np.clip(shade, 0.05, 3.0)[:, None].astype(np.float32)


def wall_albedo(world: World, sub: np.ndarray, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    out = np.zeros((len(p), 3), np.float32)
    seed = world.spec.seed
    y_rel = (p[:, 1] - world.height(p[:, 2]) - world.hc).astype(np.float32)
    along = p[:, 2]
    for w_idx in np.unique(sub):
        wall = world.spec.walls[int(w_idx)]
        idx = np.flatnonzero(sub == w_idx)
        z, y, fi = along[idx], y_rel[idx], f[idx]
        ws = seed + 211 * (int(w_idx) + 1)
        if wall.kind == "facade":
            base = _rgb(wall.color)[None, :] * (1 + 0.25 * tx.fbm2(z, y, fi, ws, finest=0.01, coarsest=1.0))[:, None]
            win = tx.periodic_coverage(z - wall.z0_m - 0.8, 1.4, 3.2, fi) * \
                tx.periodic_coverage(y - 1.0, 1.5, 3.0, fi) * (y > 0.8) * (y < wall.height_m - 0.8)
            glass = np.array([0.1, 0.12, 0.15], np.float32)[None, :] * \
                (1 + 0.8 * tx.value2(z, y, 1.5, ws + 1))[:, None]
            out[idx] = base * (1 - win[:, None]) + glass * win[:, None]
        elif wall.kind == "hedge":
            n = tx.fbm2(z, y, fi, ws, finest=0.015, coarsest=0.6, gain=0.9)
            out[idx] = _rgb(wall.color)[None, :] * np.clip(1 + 2.2 * n, 0.2, 3)[:, None]
        else:
            out[idx] = _rgb(wall.color)[None, :] * (1 + 0.3 * tx.fbm2(z, y, fi, ws, finest=0.01, coarsest=0.5))[:, None]
    return out


def raised_albedo(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Sidewalk paving next to the curb, grass beyond."""
    road = world.spec.road
    seed = world.spec.seed
    x, z = p[:, 0], p[:, 2]
    s = world.lateral(x, z)
    beyond = world.beyond_kerb(s)
    walk = (beyond < road.sidewalk_m)
    tiles = 1 - 0.35 * np.maximum(tx.periodic_coverage(s + 0.01, 0.015, 0.3, f), tx.periodic_coverage(z, 0.015, 0.3, f))
    n = tx.fbm2(x, z, f, seed + 21, finest=0.008, coarsest=0.5)
    paving = _rgb(road.sidewalk)[None, :] * ((1 + 0.5 * n) * tiles)[:, None]
    g = tx.fbm2(x, z, f, seed + 22, finest=0.01, coarsest=2.0, gain=0.9)
    grass = _rgb(road.grass)[None, :] * np.clip(1 + 1.6 * g, 0.3, 3)[:, None]
    return np.where(walk[:, None], paving, grass).astype(np.float32)


def surface_normals(world: World, kind: np.ndarray, p: np.ndarray, prim_n: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Unit normals (N, 3) facing the viewer."""
    n = np.zeros((len(p), 3), np.float32)
    ground = (kind == ROAD) | (kind == RAISED)
    n[ground, 1] = 1.0
    n[ground, 2] = -world.slope(p[ground, 2])
    side = (kind == CURB) | (kind == WALL)
    n[side, 0] = 1.0
    n[side, 2] = -world.curve * p[side, 2]
    n[kind == BACKDROP, 2] = -1.0
    prim = kind >= PRIM0
    n[prim] = prim_n[prim]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    flip = (n * d).sum(1) > 0
    n[flip] *= -1
    return n


def shade(world: World, t, kind, sub, prim_n, o, dx, dy, dz, fx: float, supersample: int) -> np.ndarray:
    """Linear radiance (h, w, 3) float32 of one cast."""
    h, w = t.shape
    out = np.zeros((h * w, 3), np.float32)
    kind, sub, t = kind.ravel(), sub.ravel(), t.ravel()
    d = np.stack([dx.ravel(), dy.ravel(), dz.ravel()], 1)
    sky = kind == SKY
    if sky.any():
        out[sky] = style_of(world).sky(world, d[sky, 0], d[sky, 1], d[sky, 2])
    idx = np.flatnonzero(~sky)
    if idx.size == 0:
        return out.reshape(h, w, 3)
    ki, ti, di = kind[idx], t[idx], d[idx]
    p = o[None, :] + ti[:, None] * di
    nrm = surface_normals(world, ki, p, prim_n.reshape(-1, 3)[idx], di)
    dn = np.linalg.norm(di, axis=1)
    cos_i = np.abs((nrm * di).sum(1)) / dn
    f = (ti * dn / fx / np.maximum(cos_i, 0.05) / supersample).astype(np.float32)

    style = style_of(world)
    alb = np.zeros((idx.size, 3), np.float32)
    for k, fn in ((ROAD, road_albedo), (RAISED, style.raised)):
        m = ki == k
        if m.any():
            alb[m] = fn(world, p[m], f[m])
    for k, fn in ((CURB, style.curb), (BACKDROP, style.backdrop)):
        m = ki == k
        if m.any():
            alb[m] = fn(world, p[m], f[m])
    m = ki == WALL
    if m.any():
        alb[m] = style.wall(world, sub[idx][m], p[m], f[m])
    for i in np.unique(ki[ki >= PRIM0]):
        m = ki == i
        alb[m] = style.object(world, int(i) - PRIM0, p[m], f[m])

    sun = world.sun
    cos_s = np.clip(nrm @ sun.astype(np.float32), 0, 1)
    vis = np.ones(idx.size, np.float32)
    lit = cos_s > 0
    if lit.any():
        li = np.flatnonzero(lit)
        pl = p[li] + nrm[li] * 2e-3
        v = world.shadow_of_walls(pl, sun)
        v *= world.shadow_of_prims(pl, sun)
        gnd = (ki[li] == ROAD) | (ki[li] == RAISED)
        if gnd.any():
            v[gnd] *= flat_shadow(world, p[li][gnd], f[li][gnd])
        vis[li] = v
    out[idx] = style.lighting(world, alb, nrm, cos_s, vis, ti * dn)
    return out.reshape(h, w, 3)


def curb_albedo(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.array([0.55, 0.54, 0.52], np.float32) * \
        (1 + 0.3 * tx.fbm2(p[:, 2], p[:, 1], f, world.spec.seed + 31, finest=0.005, coarsest=0.5))[:, None]


def backdrop_albedo(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    g = tx.fbm2(p[:, 0], p[:, 1], f, world.spec.seed + 41, finest=0.2, coarsest=20.0, gain=0.9)
    return _rgb(world.spec.backdrop)[None, :] * np.clip(1 + 1.5 * g, 0.3, 3)[:, None]


def lambert(world: World, alb, nrm, cos_s, vis, dist) -> np.ndarray:
    """Style A lighting: grey ambient sky light and sun, no haze."""
    light = world.spec.light
    irr = light.ambient * (0.75 + 0.25 * nrm[:, 1]) + light.sun * cos_s * vis
    return alb * irr[:, None].astype(np.float32)


def style_of(world: World):
    from services.camera.synth.styles import style_generators

    return style_generators(world.spec.style)
