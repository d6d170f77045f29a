"""Visibility: road the right camera cannot see is not a test of free space against obstacle.

A surface point at column u with disparity d appears in the right image at x = u − d. Seen from
the right camera, a nearer surface (larger d) shifts further left and covers what lies just left
of its left edge in the left image. A road pixel (u, v), with the road's disparity d_r(v), is
hidden when a pixel u' to its right maps onto or past it:

    min_{u' > u} (u' − d(u'))  <  u − d_r(v) − tol,

d(u') being the SGM disparity (invalid pixels never occlude). For a patch only the surfaces to
the right of the patch itself count as occluders: SGM fattens a nearer surface over the hidden
strip beside it, so a patch's own SGM values cannot tell hidden road from the surface's edge.
A patch with a large share of hidden pixels is *untestable*: under H_f its right-image partner
is another surface, so both planes fit badly and their ratio decides nothing. Low obstacles
hide almost nothing: road and obstacle meet at the foot, and a point h rows higher is hidden
over only Δd·h columns (Δd the road slant, ~0.19 px per row for the Lost and Found rig).

Example: a surface at disparity 12 from column 20 on, in front of a road at disparity 4, hides
the road up to 12 − 4 = 8 columns left of its edge (the tolerance spares the outermost one):
    >>> d = np.full((8, 40), 4.0, np.float32); d[:, 20:30] = 12.0
    >>> grid = Grid(v_s=np.array([0]), u_s=np.array([4, 12, 22]), size=8)
    >>> hidden_share(d, np.full(8, 4.0), grid, tol_px=0.5).round(3).tolist()
    [[0.0, 0.875, 0.0]]

The patch at 22 … 29 lies on the surface: beyond it is road again, which hides nothing. A patch
straddling the surface's left edge counts the surface's pixels too (under H_f they would be
hidden); that only matters for surfaces rising high above the road beside them.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.fpht.hypotheses import Grid, integral_sums


def tall_surface_mask(disparity: np.ndarray, fy_over_fb: float, max_height_m: float,
                      tol_px: float = 1.0, tol_rel: float = 0.02, near_px: float = np.inf) -> np.ndarray:
    """(h, w) bool: pixels whose surface SGM still sees ``max_height_m`` higher up (same column).

    ``fy_over_fb`` = fy / (fx·B): a height of h metres at disparity d spans h·d·fy/(fx·B) rows.
    Where that row lies above the image the top row stands in for it. Pixels at ``near_px`` or
    more are always in the mask: a band whose SGM range ends there sees nearer surfaces as its
    last disparity, a lower bound of theirs.
    """
    d = np.asarray(disparity, np.float32)
    h, w = d.shape
    up = np.rint(max_height_m * fy_over_fb * d).astype(np.int64)
    rows = np.clip(np.arange(h)[:, None] - up, 0, h - 1)
    above = np.take_along_axis(d, rows, axis=0)
    return (d > 0) & (((up > 0) & (np.abs(above - d) <= tol_px + tol_rel * d)) | (d >= near_px))


def tall_share(tall: np.ndarray, grid: Grid) -> np.ndarray:
    """(Gi, Gj): share of every patch's pixels in ``tall`` (:func:`tall_surface_mask`)."""
    top = int(grid.v_s.min(initial=0))
    return integral_sums(cv2.integral(tall[top:].astype(np.uint8)), grid, top) / float(grid.size ** 2)


def nearest_right(disparity: np.ndarray, occluder: np.ndarray | None = None) -> np.ndarray:
    """(h, w + 1): entry [v, u] = min over u' ≥ u of (u' − d(u')) (inf past the last column).

    Only valid pixels where ``occluder`` holds (default all) count.
    """
    d = np.asarray(disparity, np.float32)
    h, w = d.shape
    ok = (d > 0) if occluder is None else (d > 0) & occluder
    x_right = np.where(ok, np.arange(w, dtype=np.float32)[None, :] - d, np.inf)
    suffix = np.minimum.accumulate(x_right[:, ::-1], axis=1)[:, ::-1]
    return np.concatenate([suffix, np.full((h, 1), np.inf, np.float32)], axis=1)


def hidden_share(disparity: np.ndarray, road_d: np.ndarray, grid: Grid, tol_px: float = 1.0,
                 occluder: np.ndarray | None = None) -> np.ndarray:
    """(Gi, Gj): share of every patch whose road partner is covered by a surface right of the patch.

    Args:
        disparity: (h, w) SGM disparity, px, 0 = invalid.
        road_d: (h,) disparity of the road hypothesis on each row, px.
        tol_px: margin of the comparison, px (SGM noise).
        occluder: (h, w) bool, the pixels that may occlude (:func:`tall_surface_mask`); None = all.
    """
    P = grid.size
    rows = grid.v_s[:, None] + np.arange(P)[None, :]  # (Gi, P)
    occ = nearest_right(disparity, occluder)[rows][:, :, np.minimum(grid.u_s + P, disparity.shape[1])]  # (Gi, P, Gj)
    rd = np.asarray(road_d, np.float32)[rows][:, :, None]
    return _hidden_pixels(occ, tol_px, rd, grid.u_s[None, None, :], P).sum(axis=1) / float(P * P)


def _hidden_pixels(occ, tol_px: float, rd, u0, P: int):
    """Of a patch row's P pixels from column u0, how many are hidden as road of disparity rd behind
    a nearest right-hand occluder reaching occ = min(u' − d(u')) (inf: none), elementwise: pixel
    u0 + q is hidden where q > occ + tol + rd − u0."""
    first_hidden = np.floor(occ + tol_px + rd - u0) + 1
    return P - np.clip(np.where(np.isfinite(first_hidden), first_hidden, P), 0, P)


def hidden_behind_nearer(disparity: np.ndarray, road_d: np.ndarray, grid: Grid, pi: np.ndarray, pj: np.ndarray,
                         alpha: np.ndarray, tol_px: float, margin_px: float, margin_rel: float) -> np.ndarray:
    """(n,): for the patches (pi[k], pj[k]) whose obstacle plane has disparity alpha[k], the share
    of pixels that, as road, would be hidden behind a surface right of the patch that is *nearer
    than that plane* (SGM d > alpha + margin_px + margin_rel·alpha), of any height.

    A low surface hides road as a car does, but letting every SGM pixel occlude (the tall-only
    rule's alternative) makes an obstacle hide its own left part: its right part is nearer than
    the road behind its left part. A surface nearer than the patch's own obstacle plane is
    another surface, so the patch's point stands on road the right camera sees beside it, or on
    nothing at all: an obstacle point there decides nothing.

    Example: a surface at disparity 12 from column 20 on, in front of a road at disparity 4; a
    point at 16…23 on it (alpha 12) hides nothing, a road patch left of it with an obstacle plane
    at 6 is mostly hidden:
        >>> d = np.full((8, 40), 4.0, np.float32); d[:, 20:30] = 12.0
        >>> grid = Grid(v_s=np.array([0]), u_s=np.array([12, 16]), size=8)
        >>> hidden_behind_nearer(d, np.full(8, 4.0, np.float32), grid, np.array([0, 0]), np.array([0, 1]),
        ...                      np.array([6.0, 12.0], np.float32), 0.5, 0.5, 0.05).round(3).tolist()
        [0.875, 0.0]
    """
    d = np.asarray(disparity, np.float32)
    w = d.shape[1]
    P = grid.size
    a = np.asarray(alpha, np.float32)
    lim = a + np.float32(margin_px) + np.float32(margin_rel) * a
    rd = np.asarray(road_d, np.float32)
    cols = np.arange(w, dtype=np.float32)
    out = np.zeros(len(pi), np.float64)
    for k, (i, j) in enumerate(zip(pi, pj)):
        rows = np.arange(grid.v_s[i], min(grid.v_s[i] + P, d.shape[0]))
        right = int(grid.u_s[j]) + P
        seg = d[rows, right:]
        occ = np.where(seg > lim[k], cols[right:] - seg, np.float32(np.inf)).min(axis=1, initial=np.inf)
        out[k] = _hidden_pixels(occ, tol_px, rd[rows], grid.u_s[j], P).sum() / float(P * P)
    return out
