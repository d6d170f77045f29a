"""Hand-built disparity maps with known answers: a flat road and fronto-parallel boxes on it."""

from __future__ import annotations

import numpy as np

from services.common.geometry import LAF_CAMERA_2048, disparity_px, road_disparity

CAM = LAF_CAMERA_2048.scaled(512)  # 512 × 256


def flat_road(cam=CAM) -> np.ndarray:
    """(H, W) float32 disparity of a flat road; 0 (invalid, as unmatched sky) above the horizon."""
    road = np.maximum(road_disparity(np.arange(cam.height, dtype=float), cam), 0.0)
    return np.repeat(road[:, None], cam.width, axis=1).astype(np.float32)


def foot_row(distance_m: float, cam=CAM) -> int:
    """Last image row of the road in front of a box at ``distance_m`` (where it touches the road)."""
    road = road_disparity(np.arange(cam.height, dtype=float), cam)
    return int(np.argmin(np.abs(road - disparity_px(distance_m, cam))))


def add_box(d: np.ndarray, distance_m: float, u0: int, u1: int, height_m: float, cam=CAM) -> tuple[int, int]:
    """Paint a fronto-parallel box standing on the road; returns its (top, bottom) rows."""
    bottom = foot_row(distance_m, cam)
    top = max(int(round(bottom - height_m * cam.fy / distance_m)) + 1, 0)
    d[top: bottom + 1, u0:u1] = disparity_px(distance_m, cam)
    return top, bottom


def noisy(d: np.ndarray, sigma: float = 0.3, outliers: float = 0.03, holes: float = 0.05, seed: int = 0) -> np.ndarray:
    """Gaussian noise, uniform outliers and invalid holes where ``d`` is valid."""
    rng = np.random.default_rng(seed)
    valid = d > 0
    out = d + rng.normal(0, sigma, d.shape).astype(np.float32)
    wild = valid & (rng.random(d.shape) < outliers)
    out[wild] = rng.uniform(0.5, 40, wild.sum())
    out[valid & (rng.random(d.shape) < holes)] = 0
    out[~valid] = 0
    return np.clip(out, 0, None).astype(np.float32)
