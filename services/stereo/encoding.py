"""Lost and Found / Cityscapes disparity files: uint16 with p = d·256 + 1, 0 = invalid."""

from __future__ import annotations

import cv2
import numpy as np

_MAX_PX = (65535 - 1) / 256.0


def encode_laf(disparity_px: np.ndarray) -> np.ndarray:
    """(H, W) float disparity in px (0 = invalid) → (H, W) uint16 file values.

    Example:
        >>> encode_laf(np.array([[0.0, 1.0, 10.5]], np.float32)).tolist()
        [[0, 257, 2689]]
    """
    d = np.asarray(disparity_px, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got shape {d.shape}")
    valid = np.isfinite(d) & (d > 0)
    p = np.where(valid, np.rint(np.clip(d, 0, _MAX_PX) * 256.0) + 1.0, 0.0)
    return p.astype(np.uint16)


def decode_laf(values: np.ndarray) -> np.ndarray:
    """(H, W) uint16 file values → float32 px, 0 where invalid."""
    p = np.asarray(values)
    if p.dtype != np.uint16 or p.ndim != 2:
        raise ValueError(f"a Lost and Found disparity is (H, W) uint16, got {p.dtype} {p.shape}")
    return np.where(p > 0, (p.astype(np.float32) - 1.0) / 256.0, 0.0).astype(np.float32)


def to_input_resolution(disparity_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """Disparity at processing resolution → another image size (values scale with the width).

    Nearest-neighbour resampling so invalid (0) pixels never blend into valid ones.
    """
    h, w = disparity_px.shape
    if (w, h) == (width, height):
        return disparity_px.astype(np.float32, copy=True)
    up = cv2.resize(disparity_px, (width, height), interpolation=cv2.INTER_NEAREST)
    return (up * (width / w)).astype(np.float32)
