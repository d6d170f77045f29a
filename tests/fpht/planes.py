"""Tiny exact stereo scenes for tests: a textured road (flat or with a crest), fronto-parallel boxes,
painted road marks and shadows, ray-cast for both cameras with world-anchored texture.

Only a test helper; the product renderer lives in services/camera/synth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from proto.messages import CameraModel


@dataclass
class Box:
    """Fronto-parallel face at depth z_m, lateral x0..x1 (m), from the road up to height_m."""

    z_m: float
    x0_m: float
    x1_m: float
    height_m: float
    albedo: float = 0.55  # mean brightness relative to the road texture's 0.5


@dataclass
class Mark:
    """Road paint (gain > 1) or shadow (gain < 1) on the rectangle x0..x1, z0..z1 of the road."""

    x0_m: float
    x1_m: float
    z0_m: float
    z1_m: float
    gain: float


@dataclass
class Scene:
    camera: CameraModel
    boxes: list[Box] = field(default_factory=list)
    marks: list[Mark] = field(default_factory=list)
    crest_z_m: float | None = None  # beyond this depth the road falls away with crest_slope
    crest_slope: float = 0.0  # metres of drop per metre of depth beyond the crest (grows linearly)
    noise_sigma: float = 1.0
    right_gain: float = 1.0
    right_offset: float = 0.0
    seed: int = 0


def _lattice(seed: int, n: int = 4096) -> np.ndarray:
    return np.random.default_rng(seed).random((n, n)).astype(np.float32)


def _value_noise(lat: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bilinear value noise on an integer lattice at real coordinates (a, b)."""
    n = lat.shape[0]
    a0, b0 = np.floor(a), np.floor(b)
    fa, fb = a - a0, b - b0
    i0, j0 = a0.astype(np.int64) % n, b0.astype(np.int64) % n
    i1, j1 = (i0 + 1) % n, (j0 + 1) % n
    return ((lat[i0, j0] * (1 - fb) + lat[i0, j1] * fb) * (1 - fa)
            + (lat[i1, j0] * (1 - fb) + lat[i1, j1] * fb) * fa)


def _road_height(scene: Scene, z: np.ndarray) -> np.ndarray:
    if scene.crest_z_m is None:
        return np.zeros_like(z)
    beyond = np.clip(z - scene.crest_z_m, 0, None)
    return -scene.crest_slope * beyond ** 2 / 2.0


def _shade(scene: Scene, cam_x: float, u: np.ndarray, v: np.ndarray, lat: np.ndarray) -> np.ndarray:
    cam = scene.camera
    x = (u - cam.u0) / cam.fx
    y = (v - cam.v0) / cam.fy
    c, s = np.cos(cam.pitch_rad), np.sin(cam.pitch_rad)
    down = y * c + s
    fwd = -y * s + c
    out = np.full(u.shape, 0.8, np.float32)  # sky
    hit = down > 1e-6
    t = np.where(hit, cam.height_m / np.maximum(down, 1e-6), 1e9)
    for _ in range(8):  # Newton on H - t·down - h(t·fwd) = 0 (exact for a flat road at once)
        z = t * fwd
        g = cam.height_m - t * down - _road_height(scene, z)
        dz = 1e-3
        dh = (_road_height(scene, z + dz) - _road_height(scene, z - dz)) / (2 * dz)
        t = t - g / (-down - dh * fwd)
    road = hit & (t > 0) & (t * fwd < 400)
    X, Z = cam_x + t * x, t * fwd
    tex = 0.5 * _value_noise(lat, X / 0.03, Z / 0.12) + 0.3 * _value_noise(lat, X / 0.25 + 1000, Z / 0.6) + 0.1
    for mk in scene.marks:
        inside = (X >= mk.x0_m) & (X <= mk.x1_m) & (Z >= mk.z0_m) & (Z <= mk.z1_m)
        tex = np.where(inside, tex * mk.gain, tex)
    out = np.where(road, tex, out)
    depth = np.where(road, Z, np.inf)
    for k, bx in enumerate(scene.boxes):
        tb = bx.z_m / fwd
        Xb = cam_x + tb * x
        Yb = cam.height_m - tb * down  # height over a flat road
        inside = (fwd > 0) & (Xb >= bx.x0_m) & (Xb <= bx.x1_m) & (Yb >= 0) & (Yb <= bx.height_m) & (bx.z_m < depth)
        btex = bx.albedo + 0.35 * (_value_noise(lat, Xb / 0.02 + 2000 + 50 * k, Yb / 0.02) - 0.5)
        out = np.where(inside, btex, out)
        depth = np.where(inside, bx.z_m, depth)
    return out


def render_pair(scene: Scene, supersample: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left, right) uint8 grey (H, W) and the left image's true disparity (px, 0 for sky)."""
    cam = scene.camera
    lat = _lattice(1234)
    rng = np.random.default_rng(scene.seed)
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    imgs = []
    for cam_x in (0.0, cam.baseline_m):
        acc = np.zeros(u.shape, np.float64)
        for i in range(supersample):
            for j in range(supersample):
                du, dv = (i + 0.5) / supersample - 0.5, (j + 0.5) / supersample - 0.5
                acc += _shade(scene, cam_x, u + du, v + dv, lat)
        imgs.append(acc / supersample ** 2)
    left = imgs[0] * 255 + rng.normal(0, scene.noise_sigma, u.shape)
    right = (imgs[1] * 255) * scene.right_gain + scene.right_offset + rng.normal(0, scene.noise_sigma, u.shape)
    disp = true_disparity(scene)
    return np.clip(left, 0, 255).astype(np.uint8), np.clip(right, 0, 255).astype(np.uint8), disp


def true_disparity(scene: Scene) -> np.ndarray:
    cam = scene.camera
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    x = (u - cam.u0) / cam.fx
    y = (v - cam.v0) / cam.fy
    c, s = np.cos(cam.pitch_rad), np.sin(cam.pitch_rad)
    down, fwd = y * c + s, -y * s + c
    t = np.where(down > 1e-6, cam.height_m / np.maximum(down, 1e-6), np.inf)
    for _ in range(8):
        z = t * fwd
        g = cam.height_m - t * down - _road_height(scene, z)
        dh = (_road_height(scene, z + 1e-3) - _road_height(scene, z - 1e-3)) / 2e-3
        with np.errstate(invalid="ignore"):
            t = np.where(np.isfinite(t), t - g / (-down - dh * fwd), t)
    # ray parameter t is the camera-frame depth (rays are (x, y, 1)); disparity = fx·B/t
    t = np.where(np.isfinite(t) & (t * fwd > 0) & (t * fwd < 400), t, np.inf)
    for bx in scene.boxes:
        tb = bx.z_m / fwd
        Xb, Yb = tb * x, cam.height_m - tb * down
        inside = (Xb >= bx.x0_m) & (Xb <= bx.x1_m) & (Yb >= 0) & (Yb <= bx.height_m) & (tb < t)
        t = np.where(inside, tb, t)
    d = np.where(np.isfinite(t), cam.fx * cam.baseline_m / t, 0.0)
    return d.astype(np.float32)


def laf_camera(width: int = 1024) -> CameraModel:
    from services.common.geometry import LAF_CAMERA_2048

    return LAF_CAMERA_2048.scaled(width)
