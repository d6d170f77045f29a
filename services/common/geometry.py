"""Stereo geometry of a rectified, pitched rig over a road (DESIGN §3).

Camera axes: x right, y down, z forward; pitch > 0 looks down. All functions are vectorised.

Example:
    >>> from proto.messages import CameraModel
    >>> cam = CameraModel(1000.0, 1000.0, 512.0, 256.0, 0.2, 1.0, 0.0, 1024, 512)
    >>> float(road_disparity(356.0, cam))  # 100 rows below the horizon of a level camera
    20.0
    >>> float(depth_m(20.0, cam))
    10.0
"""

from __future__ import annotations

import numpy as np

from proto.messages import CameraModel


def depth_m(disparity_px, cam: CameraModel):
    """Depth Z = fx·B/d; inf where d <= 0."""
    d = np.asarray(disparity_px, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.where(d > 0, cam.fx * cam.baseline_m / np.maximum(d, 1e-12), np.inf)


def disparity_px(depth, cam: CameraModel):
    """Inverse of :func:`depth_m`."""
    return cam.fx * cam.baseline_m / np.asarray(depth, dtype=np.float64)


def horizon_row(cam: CameraModel) -> float:
    """Image row of the flat road's vanishing line."""
    return cam.v0 - cam.fy * np.tan(cam.pitch_rad)


def road_disparity(v, cam: CameraModel):
    """Disparity of a flat road at image row v (<= 0 above the horizon)."""
    v = np.asarray(v, dtype=np.float64)
    return (cam.baseline_m / cam.height_m) * (cam.fx / cam.fy) * (
        (v - cam.v0) * np.cos(cam.pitch_rad) + cam.fy * np.sin(cam.pitch_rad)
    )


def road_slant(cam: CameraModel) -> float:
    """Δd = B/H: change of the flat road's disparity per image row (the paper's slant)."""
    return cam.baseline_m / cam.height_m * (cam.fx / cam.fy) * np.cos(cam.pitch_rad)


def metric_height_m(rows_px, disparity, cam: CameraModel):
    """Metric extent of ``rows_px`` image rows at a given disparity (fronto-parallel)."""
    return np.asarray(rows_px, dtype=np.float64) * depth_m(disparity, cam) / cam.fy


def pixel_ray(u, v, cam: CameraModel):
    """Direction (camera axes, z = 1) of the ray through pixel (u, v)."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    return np.stack([(u - cam.u0) / cam.fx, (v - cam.v0) / cam.fy, np.ones(np.broadcast(u, v).shape)], axis=-1)


def camera_to_road(points, cam: CameraModel):
    """Camera-frame points (..., 3) → road frame (x right, up = height over road, z forward)."""
    p = np.asarray(points, dtype=np.float64)
    c, s = np.cos(cam.pitch_rad), np.sin(cam.pitch_rad)
    down = p[..., 1] * c + p[..., 2] * s
    fwd = -p[..., 1] * s + p[..., 2] * c
    return np.stack([p[..., 0], cam.height_m - down, fwd], axis=-1)


LAF_CAMERA_2048 = CameraModel(
    fx=2268.36, fy=2268.36, u0=1048.64, v0=519.27, baseline_m=0.2221, height_m=1.18, pitch_rad=0.05,
    width=2048, height=1024,
)
"""The Lost and Found rig at full resolution (DESIGN §3); fy is taken equal to fx."""
