"""Obstacle points on the patch grid → clusters → FPHT stixels.

Points are grid cells whose test said "obstacle". Two 8-neighbouring points join a cluster when
their obstacle disparities agree (|Δd| ≤ tol_px + tol_rel·d); clusters are found by min-label
propagation over the grid (vectorised; it converges in about the cluster's diameter in cells).
Each cluster is then cut into column bands of ``stixel_width`` px, one stixel per band.
"""

from __future__ import annotations

import numpy as np

from services.fpht import kernels

_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))


def _shift(a: np.ndarray, di: int, dj: int, fill) -> np.ndarray:
    """b[i, j] = a[i + di, j + dj] (``fill`` outside)."""
    out = np.full_like(a, fill)
    h, w = a.shape
    src = a[max(di, 0):h + min(di, 0), max(dj, 0):w + min(dj, 0)]
    out[max(-di, 0):h + min(-di, 0), max(-dj, 0):w + min(-dj, 0)] = src
    return out


def label_clusters(points: np.ndarray, disparity: np.ndarray, tol_px: float, tol_rel: float,
                   compiled: bool = True) -> np.ndarray:
    """(Gi, Gj) int32 cluster labels (−1 where no point); labels are 0..n−1, in the order of each
    cluster's first cell. ``compiled``: union-find in numba (services.fpht.kernels), the same labels.

    Example:
        >>> pts = np.array([[1, 1, 0, 1]], bool)
        >>> d = np.array([[10.0, 10.5, 0.0, 10.0]])
        >>> label_clusters(pts, d, 1.0, 0.0).tolist()
        [[0, 0, -1, 1]]
    """
    if compiled:
        return kernels.cluster_labels(np.ascontiguousarray(points, np.bool_),
                                      np.ascontiguousarray(disparity, np.float32), float(tol_px), float(tol_rel))
    gi, gj = points.shape
    big = np.int64(gi * gj + 1)
    lab = np.where(points, np.arange(gi * gj, dtype=np.int64).reshape(gi, gj), big)
    links = []
    for di, dj in _NEIGHBOURS:
        nb_pts = _shift(points, di, dj, False)
        nb_d = _shift(disparity, di, dj, 0.0)
        tol = tol_px + tol_rel * np.maximum(disparity, nb_d)
        links.append((di, dj, points & nb_pts & (np.abs(disparity - nb_d) <= tol)))
    for _ in range(gi * gj):
        prev = lab
        for di, dj, ok in links:
            nb = _shift(lab, di, dj, big)
            lab = np.where(ok, np.minimum(lab, nb), lab)
            back = _shift(np.where(ok, lab, big), -di, -dj, big)  # the same link seen from the neighbour
            lab = np.minimum(lab, back)
        if np.array_equal(lab, prev):
            break
    out = np.full((gi, gj), -1, np.int32)
    if points.any():
        _, dense = np.unique(lab[points], return_inverse=True)
        out[points] = dense.astype(np.int32)
    return out
