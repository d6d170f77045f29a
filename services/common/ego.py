"""The own vehicle in the image (the camera's ego mask), as it travels with every frame.

The camera turns its configured mask (``services.camera.config.EgoMask``) into a coarse cell grid
(:data:`proto.messages.EGO_CELL_PX` pixels per cell, a cell counting as own vehicle when any of its
pixels does) and sends it in each ``StereoFrame``; every consumer reads that one fact from the
frame: UON makes those pixels background, FPHT drops stixels standing on them, and the fusion,
whose candidates are the two channels' stixels, never sees any there.
"""

from __future__ import annotations

import cv2
import numpy as np

from proto.messages import EGO_CELL_PX, ego_cells_shape


def cells_from_mask(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool own-vehicle pixels → (ceil(H/8), ceil(W/8)) uint8 cells, 1 where any pixel is.

    Example:
        >>> m = np.zeros((20, 20), bool); m[17:, :] = True
        >>> cells_from_mask(m).tolist()
        [[0, 0, 0], [0, 0, 0], [1, 1, 1]]
    """
    h, w = mask.shape
    rows, cols = ego_cells_shape(w, h)
    padded = np.zeros((rows * EGO_CELL_PX, cols * EGO_CELL_PX), bool)
    padded[:h, :w] = mask
    return padded.reshape(rows, EGO_CELL_PX, cols, EGO_CELL_PX).any(axis=(1, 3)).astype(np.uint8)


def mask_on_grid(cells: np.ndarray, image_width: int, image_height: int, shape: tuple[int, int]) -> np.ndarray:
    """The cells as a bool mask on a grid of ``shape`` (h, w) covering the whole image."""
    h, w = shape
    full = np.repeat(np.repeat(cells > 0, EGO_CELL_PX, axis=0), EGO_CELL_PX, axis=1)[:image_height, :image_width]
    if full.shape == (h, w):
        return full
    return cv2.resize(full.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0


def on_ego(cols: dict[str, np.ndarray], cells: np.ndarray, image_width: int, image_height: int,
           share: float = 0.5) -> np.ndarray:
    """(n,) bool: stixels (input pixels) with at least ``share`` of their area on the own vehicle."""
    n = len(cols["u"])
    if n == 0:
        return np.zeros(0, bool)
    full = mask_on_grid(cells, image_width, image_height, (image_height, image_width)).astype(np.int64)
    ii = np.zeros((image_height + 1, image_width + 1), np.int64)
    ii[1:, 1:] = full.cumsum(0).cumsum(1)
    u0 = np.clip(cols["u"].astype(np.int64), 0, image_width)
    u1 = np.clip(u0 + cols["width"].astype(np.int64), 0, image_width)
    v0 = np.clip(cols["v_top"].astype(np.int64), 0, image_height)
    v1 = np.clip(cols["v_bottom"].astype(np.int64) + 1, 0, image_height)
    inside = ii[v1, u1] - ii[v0, u1] - ii[v1, u0] + ii[v0, u0]
    area = np.maximum((u1 - u0) * (v1 - v0), 1)
    return inside >= share * area
