"""Hard negatives: paint on the road (lane lines, bars, arrows, patches, tar seams), labelled free space.

UON's false positives out of style lie on road markings and seams: flat, sharp-edged, high-contrast
things on the road, which is also what a pasted obstacle looks like to a network that has seen few
markings. A marking differs from an obstacle by its geometry: it lies in the road plane, so it is
foreshortened with distance (a 3 m dash at 40 m is a few rows tall and many columns wide), has no
contact shadow and no lit top. The data loader therefore paints decals into the road plane of each
crop through the frame's camera (a homography from the road patch to the image), and leaves the
labels as they are: what is painted on free space is free space.

Pure numpy / OpenCV on arrays; :class:`services.uon.data.CropSampler` calls :func:`paint_decals`
before it pastes obstacles (an obstacle may stand on a marking, never the reverse).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import camera_to_road, pixel_ray
from services.uon.composite import free_spot
from services.uon.labels import FREE

KINDS = ("dash", "bar", "arrow", "patch", "seam", "glyphs")
_CANVAS = 96  # top-down raster of one decal's footprint (px per side)


@dataclasses.dataclass
class DecalOptions:
    per_crop: float = 1.5  # mean number of decals painted into one crop (Poisson)
    distance_m: tuple[float, float] = (4.0, 110.0)


@dataclasses.dataclass
class Decal:
    """What one decal put into the image: its kind, distance and image box (rows, columns)."""

    kind: str
    distance_m: float
    box: tuple[int, int, int, int]  # r0, r1, c0, c1 (end exclusive)


def road_to_image(points: np.ndarray, cam: CameraModel) -> np.ndarray:
    """Road-frame points (..., 3: x right, up, z forward) → (..., 2) image (u, v); inverse of
    :func:`services.common.geometry.camera_to_road` followed by the projection."""
    p = np.asarray(points, np.float64)
    c, s = math.cos(cam.pitch_rad), math.sin(cam.pitch_rad)
    down, fwd = cam.height_m - p[..., 1], p[..., 2]
    y, z = down * c - fwd * s, down * s + fwd * c
    return np.stack([cam.u0 + cam.fx * p[..., 0] / z, cam.v0 + cam.fy * y / z], axis=-1)


def _footprint(rng: np.random.Generator, kind: str) -> tuple[float, float, float]:
    """(length along the road, width across it, yaw) in metres / radians."""
    if kind == "dash":
        return rng.uniform(1.0, 6.0), rng.uniform(0.1, 0.25), rng.normal(0, 0.05)
    if kind == "bar":
        return rng.uniform(0.2, 0.6), rng.uniform(0.5, 3.5), rng.normal(0, 0.05)
    if kind == "arrow":
        return rng.uniform(2.0, 5.0), rng.uniform(0.5, 1.5), rng.normal(0, 0.05)
    if kind == "patch":
        return rng.uniform(0.4, 3.0), rng.uniform(0.4, 3.0), rng.uniform(-0.8, 0.8)
    if kind == "seam":
        return rng.uniform(1.0, 10.0), rng.uniform(0.02, 0.08), rng.uniform(-1.6, 1.6)
    return rng.uniform(1.0, 3.0), rng.uniform(0.8, 2.5), rng.normal(0, 0.05)  # glyphs: painted letters


def _shape(rng: np.random.Generator, kind: str) -> np.ndarray:
    """(_CANVAS, _CANVAS) float32 alpha of the footprint seen from above; row 0 is the far end."""
    n = _CANVAS
    a = np.zeros((n, n), np.uint8)
    if kind in ("dash", "bar"):
        a[:] = 255
    elif kind == "arrow":
        shaft = int(n * rng.uniform(0.3, 0.45))
        cv2.rectangle(a, (n // 2 - shaft // 3, n // 3), (n // 2 + shaft // 3, n - 1), 255, -1)
        cv2.fillPoly(a, [np.array([[0, n // 3], [n - 1, n // 3], [n // 2, 0]], np.int32)], 255)
    elif kind == "patch":
        if rng.random() < 0.5:
            cv2.ellipse(a, (n // 2, n // 2), (n // 2 - 1, n // 2 - 1), 0, 0, 360, 255, -1)
        else:
            a[:] = 255
    elif kind == "seam":  # a wandering crack or tar line along the canvas
        xs = np.cumsum(rng.normal(0, 1.5, n)) + n / 2
        pts = np.stack([np.clip(xs, 0, n - 1), np.arange(n)], 1).astype(np.int32)
        cv2.polylines(a, [pts], False, 255, thickness=max(2, n // 12))
    else:  # glyphs: a few block letters side by side
        k = int(rng.integers(2, 6))
        w = n // k
        for i in range(k):
            for _ in range(int(rng.integers(1, 4))):
                x0, x1 = sorted(rng.integers(i * w, (i + 1) * w, 2))
                y0, y1 = sorted(rng.integers(0, n, 2))
                cv2.rectangle(a, (int(x0), int(y0)), (int(x1) + 1, int(y1) + 1), 255, -1)
    alpha = a.astype(np.float32) / 255.0
    if rng.random() < 0.5:  # worn paint
        g = cv2.resize(rng.uniform(0.3, 1.0, (6, 6)).astype(np.float32), (n, n), interpolation=cv2.INTER_CUBIC)
        alpha *= np.clip(g, 0, 1)
    return alpha


def _colour(rng: np.random.Generator, road_rgb: np.ndarray) -> np.ndarray:
    r = rng.random()
    if r < 0.4:  # white paint
        return np.clip(rng.uniform(170, 255) * rng.uniform(0.92, 1.0, 3), 0, 255).astype(np.float32)
    if r < 0.6:  # yellow paint
        return np.array([rng.uniform(180, 250), rng.uniform(140, 210), rng.uniform(20, 90)], np.float32)
    if r < 0.8:  # tar, oil, wet patches: darker road
        return (road_rgb * rng.uniform(0.3, 0.75)).astype(np.float32)
    if r < 0.9:  # fresh or bleached surface: lighter road
        return np.clip(road_rgb * rng.uniform(1.2, 1.8), 0, 255).astype(np.float32)
    return rng.uniform(40, 230, 3).astype(np.float32)  # coloured lanes (bus, cycle)


def paint_one(rng: np.random.Generator, image: np.ndarray, classes: np.ndarray, depth: np.ndarray,
              camera: CameraModel, at: tuple[int, int], kind: str | None = None,
              footprint: tuple[float, float, float] | None = None, noise: float = 0.0) -> Decal | None:
    """Paint one decal in place (image float32 0..255) whose near end is pixel ``at`` (v, u), on
    free-space pixels only; None where none fits.

    ``kind`` and ``footprint`` (length, width along and across the road in m, yaw) fix what is drawn
    (tests); otherwise both are drawn at random.
    """
    kind = kind or KINDS[rng.integers(len(KINDS))]
    H, W = classes.shape
    v, u = at
    z = float(depth[v, u])
    if not np.isfinite(z) or z <= 0.5:
        return None
    # the near end's road point; the footprint lies in the road plane at that point's height
    p = camera_to_road(pixel_ray(u + 0.5, v + 0.5, camera) * z, camera)
    length, width, yaw = footprint or _footprint(rng, kind)
    fwd = np.array([math.sin(yaw), math.cos(yaw)])  # (x, z) along the decal
    side = np.array([fwd[1], -fwd[0]])
    base = np.array([p[0], p[2]])
    corners = [base - side * width / 2 + fwd * length, base + side * width / 2 + fwd * length,
               base + side * width / 2, base - side * width / 2]  # far-left, far-right, near-right, near-left
    road = np.array([[c[0], p[1], c[1]] for c in corners])
    if (road[:, 2] < 0.5).any():
        return None
    img_pts = road_to_image(road, camera).astype(np.float32)
    c0, r0 = np.floor(img_pts.min(0)).astype(int)
    c1, r1 = np.ceil(img_pts.max(0)).astype(int) + 1
    c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, W), min(r1, H)
    if c0 >= c1 or r0 >= r1 or (r1 - r0) * (c1 - c0) > H * W:
        return None
    n = _CANVAS
    src = np.float32([[0, 0], [n, 0], [n, n], [0, n]])
    M = cv2.getPerspectiveTransform(src, img_pts - np.float32([c0, r0]))
    alpha = cv2.warpPerspective(_shape(rng, kind), M, (c1 - c0, r1 - r0), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    alpha *= rng.uniform(0.55, 1.0) * (classes[r0:r1, c0:c1] == FREE)
    if alpha.max() < 0.05:
        return None
    region = image[r0:r1, c0:c1]
    road_rgb = region[alpha < 0.05].reshape(-1, 3).mean(0) if (alpha < 0.05).any() else region.reshape(-1, 3).mean(0)
    paint = np.broadcast_to(_colour(rng, road_rgb), region.shape).copy()
    if noise > 0:  # the sensor's noise lies over the paint too
        paint += rng.normal(0, noise, region.shape).astype(np.float32)
    region[:] = region * (1 - alpha[..., None]) + paint * alpha[..., None]
    return Decal(kind, z, (r0, r1, c0, c1))


def paint_decals(rng: np.random.Generator, image: np.ndarray, classes: np.ndarray, depth: np.ndarray,
                 camera: CameraModel, opts: DecalOptions | None = None, noise: float = 0.0) -> list[Decal]:
    """Paint a Poisson number of decals (in place) on free space at ``opts.distance_m``; labels unchanged."""
    opts = opts or DecalOptions()
    if image.dtype != np.float32 or image.shape[:2] != classes.shape or classes.shape != depth.shape:
        raise ValueError(f"paint_decals needs a float32 image and matching classes/depth, got {image.dtype} "
                         f"{image.shape}, {classes.shape}, {depth.shape}")
    out = []
    for _ in range(int(rng.poisson(opts.per_crop))):
        spot = free_spot(rng, classes, depth, opts)  # distances drawn as the obstacles' are
        if spot is None:
            break
        d = paint_one(rng, image, classes, depth, camera, at=spot[:2], noise=noise)
        if d is not None:
            out.append(d)
    return out
