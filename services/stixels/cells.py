"""The image reduced to the cells of the column DP.

A stixel band is ``stixel_width`` columns wide (the last band may be narrower); a cell is
``row_step`` rows of a band. Cells are counted **from the bottom of the image up**: cell ``k`` covers
image rows ``[H − (k+1)·row_step, H − k·row_step)``; the ``H mod row_step`` top rows are not used.
A cell's disparity is the median of its valid pixels (0 when fewer than ``min_valid_fraction`` are
valid): the median keeps a cell on one surface at an occlusion edge, where a mean would blend two.
"""

from __future__ import annotations

import numba
import numpy as np


def grid_shape(height: int, width: int, stixel_width: int, row_step: int) -> tuple[int, int]:
    """(bands, cells per band) of an (height, width) image."""
    return -(-width // stixel_width), height // row_step


def cell_rows(k, height: int, row_step: int):
    """Image rows (top, bottom inclusive) of cell(s) ``k``."""
    k = np.asarray(k)
    return height - (k + 1) * row_step, height - k * row_step - 1


@numba.njit(cache=True)
def _cell_medians(disp, sw, rs, min_valid):
    h, w = disp.shape
    ncols = (w + sw - 1) // sw
    n = h // rs
    out = np.zeros((ncols, n), np.float32)
    nvalid = np.zeros((ncols, n), np.int32)
    buf = np.empty(sw * rs, np.float32)
    for c in range(ncols):
        u0 = c * sw
        u1 = min(u0 + sw, w)
        npix = (u1 - u0) * rs
        need = max(1, int(np.ceil(min_valid * npix)))
        for k in range(n):
            v0 = h - (k + 1) * rs
            m = 0
            for v in range(v0, v0 + rs):
                for u in range(u0, u1):
                    d = disp[v, u]
                    if d > 0.0 and d < np.inf:
                        # insertion sort: cells hold a few dozen pixels
                        j = m
                        while j > 0 and buf[j - 1] > d:
                            buf[j] = buf[j - 1]
                            j -= 1
                        buf[j] = d
                        m += 1
            nvalid[c, k] = m
            if m >= need:
                if m % 2 == 1:
                    out[c, k] = buf[m // 2]
                else:
                    out[c, k] = 0.5 * (buf[m // 2 - 1] + buf[m // 2])
    return out, nvalid


def cell_disparity(disparity: np.ndarray, stixel_width: int, row_step: int,
                   min_valid_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) float disparity px (0 / non-finite invalid) → cell medians and valid-pixel counts.

    Returns:
        ((bands, n) float32 median disparity px, 0 = invalid cell; (bands, n) int32 valid pixels).

    Example:
        >>> d = np.zeros((4, 3), np.float32); d[2:, :2] = 5.0; d[3, 2] = 7.0
        >>> med, cnt = cell_disparity(d, 3, 2, 0.3)
        >>> med.tolist(), cnt.tolist()  # cell 0 is the bottom two rows
        ([[5.0, 0.0]], [[5, 0]])
    """
    d = np.ascontiguousarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got shape {d.shape}")
    if d.shape[0] < row_step:
        raise ValueError(f"disparity has {d.shape[0]} rows, fewer than row_step {row_step}")
    return _cell_medians(d, int(stixel_width), int(row_step), float(min_valid_fraction))


@numba.njit(cache=True)
def _cell_means(probs, sw, rs):
    nc, h, w = probs.shape
    ncols = (w + sw - 1) // sw
    n = h // rs
    out = np.zeros((nc, ncols, n), np.float32)
    for c in range(ncols):
        u0 = c * sw
        u1 = min(u0 + sw, w)
        inv = 1.0 / ((u1 - u0) * rs)
        for k in range(n):
            v0 = h - (k + 1) * rs
            for q in range(nc):
                s = 0.0
                for v in range(v0, v0 + rs):
                    for u in range(u0, u1):
                        s += probs[q, v, u]
                out[q, c, k] = s * inv
    return out


def cell_probs(probs: np.ndarray, stixel_width: int, row_step: int) -> np.ndarray:
    """(C, H, W) class probabilities → (C, bands, n) float32 cell means (cells as in :func:`cell_disparity`)."""
    p = np.ascontiguousarray(probs, dtype=np.float32)
    if p.ndim != 3:
        raise ValueError(f"probs must be (C, H, W), got shape {p.shape}")
    return _cell_means(p, int(stixel_width), int(row_step))
