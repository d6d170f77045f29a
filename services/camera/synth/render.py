"""Render a SceneSpec as a rectified stereo pair with exact ground truth.

Both cameras cast rays into the same :class:`World`; the right camera sits ``baseline_m`` along the
left camera's x axis. The ground truth comes from the left camera's pixel-centre rays: disparity
fx·B/Z of the hit (0 for sky and for points the right camera cannot see), labels (0 background,
1 free space = road surface, class id >= 2 on obstacles) and instance ids (class·1000 + index).

Example:
    >>> from services.camera.synth.scene import simple_scene
    >>> from services.common.geometry import LAF_CAMERA_2048
    >>> r = render(simple_scene(obstacles=[dict(shape="box", distance_m=15, lateral_m=0, width_m=0.4,
    ...            height_m=0.3, depth_m=0.3)]), LAF_CAMERA_2048.scaled(256), noise_sigma=0)
    >>> r.left.shape, r.disparity.dtype, sorted(set(r.labels.ravel().tolist()))
    ((128, 256, 3), dtype('float32'), [0, 1, 2])
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from proto.messages import CameraModel
from services.camera.synth.scene import SceneSpec
from services.camera.synth.shade import shade
from services.camera.synth.world import PRIM0, ROAD, SKY, World

# a left hit counts as seen by the right camera when the right depth there is at least this close
OCCLUSION_REL = 0.005
OCCLUSION_ABS_M = 0.01


@dataclass
class Rendered:
    left: np.ndarray  # (H, W, 3) uint8 RGB
    right: np.ndarray  # (H, W, 3) uint8 RGB
    disparity: np.ndarray  # (H, W) float32 px, 0 = invalid (sky, occluded, outside the right view)
    labels: np.ndarray  # (H, W) uint8
    instances: np.ndarray  # (H, W) int32, 0 none
    objects: list[dict] = field(default_factory=list)
    camera: CameraModel | None = None
    depth: np.ndarray | None = None  # (H, W) float32 camera depth of the left hit (m), inf for sky


def camera_rotation(cam: CameraModel) -> np.ndarray:
    """Camera -> road rotation (3, 3): pitch > 0 looks down, then roll about z and yaw about up."""
    c, s = np.cos(cam.pitch_rad), np.sin(cam.pitch_rad)
    pitch = np.array([[1.0, 0.0, 0.0], [0.0, -c, -s], [0.0, -s, c]])  # as geometry.camera_to_road
    cr, sr = np.cos(cam.roll_rad), np.sin(cam.roll_rad)
    roll = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    cy, sy = np.cos(cam.yaw_rad), np.sin(cam.yaw_rad)
    yaw = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return yaw @ pitch @ roll


class _View:
    """One camera's ray grid at a sub-pixel offset."""

    def __init__(self, cam: CameraModel, R: np.ndarray, origin: np.ndarray, off_u: float, off_v: float):
        self.cam, self.R, self.o = cam, R, origin
        self.off_u, self.off_v = off_u, off_v
        u = np.arange(cam.width, dtype=np.float64) + off_u
        v = np.arange(cam.height, dtype=np.float64) + off_v
        xn = ((u - cam.u0) / cam.fx)[None, :]
        yn = ((v - cam.v0) / cam.fy)[:, None]
        # d_road = R @ (xn, yn, 1), broadcast over the grid
        self.dx = R[0, 0] * xn + R[0, 1] * yn + R[0, 2]
        self.dy = R[1, 0] * xn + R[1, 1] * yn + R[1, 2]
        self.dz = R[2, 0] * xn + R[2, 1] * yn + R[2, 2]

    def window(self, pts: np.ndarray):
        """Ray-grid index window (rows, cols slices) covering road points pts (N, 3); None if unseen."""
        cam = (pts - self.o) @ self.R
        z = cam[:, 2]
        if (z < 0.05).all():
            return None
        H, W = self.cam.height, self.cam.width
        if (z < 0.05).any():
            return slice(0, H), slice(0, W)
        u = self.cam.u0 + self.cam.fx * cam[:, 0] / z - self.off_u
        v = self.cam.v0 + self.cam.fy * cam[:, 1] / z - self.off_v
        c0, c1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, W)
        r0, r1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, H)
        if c0 >= c1 or r0 >= r1:
            return None
        return slice(r0, r1), slice(c0, c1)

    def cast(self, world: World):
        return world.cast(self.o, self.dx, self.dy, self.dz, project=self.window)

    def radiance(self, world: World, hits, supersample: int) -> np.ndarray:
        t, kind, sub, n = hits
        return shade(world, t, kind, sub, n, self.o, self.dx, self.dy, self.dz, self.cam.fx, supersample)


def _offsets(s: int) -> list[tuple[float, float]]:
    g = (np.arange(s) + 0.5) / s - 0.5
    return [(float(a), float(b)) for b in g for a in g]


def _tone(rad: np.ndarray, exposure: float, gain: float, offset_dn: float, gamma: float,
          noise: np.ndarray | None) -> np.ndarray:
    dn = 255.0 * np.clip(rad * (exposure * gain), 0.0, 1.0) ** gamma + offset_dn
    if noise is not None:
        dn = dn + noise
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def visible_in_right(t_left: np.ndarray, t_right: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """Whether each left hit is seen by the right camera (same depth found at u − d in its row)."""
    H, W = t_left.shape
    ur = np.arange(W, dtype=np.float64)[None, :] - disparity
    inside = (ur >= 0) & (ur <= W - 1)
    c0 = np.clip(np.floor(ur), 0, W - 2).astype(np.int64)
    w = np.clip(ur - c0, 0.0, 1.0)
    tr = np.where(np.isfinite(t_right), t_right, 1e7)
    rows = np.arange(H)[:, None]
    t_interp = tr[rows, c0] * (1 - w) + tr[rows, c0 + 1] * w
    return inside & (t_interp >= t_left * (1 - OCCLUSION_REL) - OCCLUSION_ABS_M)


def render(spec: SceneSpec, camera: CameraModel, *, noise_sigma: float = 1.5, supersample: int = 1,
           seed: int = 0) -> Rendered:
    """Render ``spec`` seen by the rectified rig ``camera`` (at the output size).

    Args:
        noise_sigma: sensor noise (DN, std of a Gaussian, independent per camera and pixel).
        supersample: s × s rays per pixel averaged for the images (anti-aliasing of far thin things);
            the ground truth always comes from the pixel-centre rays.
        seed: seed of the sensor noise (the world itself depends only on ``spec``).
    Cost grows with width·height·supersample².
    """
    if supersample < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    if noise_sigma < 0:
        raise ValueError(f"noise_sigma must be >= 0, got {noise_sigma}")
    camera.check()
    world = World(spec)
    rad_l, rad_r, (hit_l, hit_r) = _radiance_and_hits(world, camera, supersample)
    (t_l, kind_l, _, _), (t_r, _, _, _) = hit_l, hit_r
    finite = np.isfinite(t_l) & (kind_l != SKY)
    disp = np.where(finite, camera.fx * camera.baseline_m / np.where(finite, t_l, 1.0), 0.0)
    disp = np.where(visible_in_right(np.where(finite, t_l, np.inf), t_r, disp) & finite, disp, 0.0)
    labels, instances = _label_images(world, spec, kind_l)

    rng = np.random.default_rng(seed)
    sens = spec.sensor
    nl = rng.normal(0.0, noise_sigma, rad_l.shape) if noise_sigma > 0 else None
    nr = rng.normal(0.0, noise_sigma, rad_l.shape) if noise_sigma > 0 else None
    left = _tone(rad_l, sens.exposure, 1.0, 0.0, sens.gamma, nl)
    right = _tone(rad_r, sens.exposure, sens.right_gain, sens.right_offset_dn, sens.gamma, nr)
    disp = disp.astype(np.float32)
    objects = _object_records(world, spec, camera, instances, disp, t_l)
    return Rendered(left=left, right=right, disparity=disp, labels=labels, instances=instances,
                    objects=objects, camera=camera, depth=np.where(finite, t_l, np.inf).astype(np.float32))


def _radiance_and_hits(world: World, camera: CameraModel, supersample: int):
    """Both cameras' radiance averaged over the s × s sub-pixel rays, and the pixel-centre ray
    hits (the ground truth comes from those)."""
    R = camera_rotation(camera)
    o_left = np.array([0.0, camera.height_m, 0.0])
    o_right = o_left + R @ np.array([camera.baseline_m, 0.0, 0.0])
    rad_l = np.zeros((camera.height, camera.width, 3), np.float32)
    rad_r = np.zeros_like(rad_l)
    offsets = _offsets(supersample)
    gt = None
    for ou, ov in offsets:
        vl, vr = _View(camera, R, o_left, ou, ov), _View(camera, R, o_right, ou, ov)
        hl, hr = vl.cast(world), vr.cast(world)
        rad_l += vl.radiance(world, hl, supersample)
        rad_r += vr.radiance(world, hr, supersample)
        if ou == 0.0 and ov == 0.0:
            gt = (hl, hr)
    rad_l /= len(offsets)
    rad_r /= len(offsets)
    if gt is None:  # even supersampling has no centre sample: cast the centre rays for the ground truth
        gt = (_View(camera, R, o_left, 0, 0).cast(world), _View(camera, R, o_right, 0, 0).cast(world))
    return rad_l, rad_r, gt


def _label_images(world: World, spec: SceneSpec, kind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """labelIds (1 road, obstacle class ids) and instanceIds from what each left pixel-centre ray hit."""
    labels = np.zeros(kind.shape, np.uint8)
    instances = np.zeros(kind.shape, np.int32)
    labels[kind == ROAD] = 1
    for i, prim in enumerate(world.prims):
        if prim.owner < 0:
            continue
        m = kind == PRIM0 + i
        ob = spec.obstacles[prim.owner]
        labels[m] = ob.class_id
        instances[m] = instance_id(ob.class_id, prim.owner)
    return labels, instances


def _object_records(world: World, spec: SceneSpec, camera: CameraModel, instances: np.ndarray,
                    disp: np.ndarray, depth: np.ndarray) -> list[dict]:
    """The objects JSON: each visible obstacle's specification and its measured ground truth."""
    from services.camera.laf import obstacle_ground_truth  # local: laf imports nothing from synth

    objects = []
    gts = {g.instance_id: g for g in obstacle_ground_truth(instances, disp, camera)}
    for k, ob in enumerate(spec.obstacles):
        iid = instance_id(ob.class_id, k)
        g = gts.get(iid)
        if g is None:
            continue  # out of view or hidden
        objects.append({
            "instance_id": iid, "class_id": ob.class_id, "shape": ob.shape,
            "distance_m": float(ob.distance_m), "lateral_m": float(ob.lateral_m),
            "width_m": float(ob.width_m), "height_m": float(ob.height_m), "depth_m": float(ob.depth_m),
            "yaw_rad": float(ob.yaw_rad), "color": [float(c) for c in ob.color],
            "bbox": list(g.bbox), "pixels": g.pixels, "height_px": g.height_px,
            "gt_distance_m": g.distance_m, "gt_height_m": g.height_m,
            "min_depth_m": float(np.min(depth[instances == iid])),
            "base_m": [float(c) for c in world.ground_point(ob.distance_m, ob.lateral_m)],  # road frame x, y, z
        })
    return objects


def instance_id(class_id: int, index: int) -> int:
    """Cityscapes instance encoding: class·1000 + index."""
    if not 0 <= index < 1000:
        raise ValueError(f"at most 1000 instances per frame, got index {index}")
    return int(class_id) * 1000 + int(index)
