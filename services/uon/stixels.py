"""UON stixels from the network's argmax image (paper §III-A, Algorithm 1).

1. The argmax image is aligned with the stixel width: within one row of a stixel column the
   obstacle label holds when the median of the obstacle indicator over the column's pixels is
   obstacle, i.e. when at least ``obstacle_fraction`` (0.5 = the median) of them are obstacle.
2. A stixel starts wherever the aligned obstacle label occurs and grows vertically until the label
   changes; a column with two separate obstacle runs yields two stixels.
3. Its 3-D position comes from the mean of the valid disparities (> 0) inside the stixel box.

Everything is vectorised: one pass over the image reduces it to (H, n_columns) sums, after which
each stixel costs a few array lookups.
"""

from __future__ import annotations

import numpy as np

from proto.messages import CHANNEL_UON, CameraModel
from services.common.geometry import depth_m, metric_height_m
from services.common.stixels import make_columns, select
from services.uon.labels import BACKGROUND, OBSTACLE


def _band_view(img: np.ndarray, sw: int, ncols: int) -> np.ndarray:
    """(H, W) -> (H, ncols, sw) view (a zero-padded copy when W is not a multiple of sw)."""
    h, w = img.shape
    pad = ncols * sw - w
    if pad:
        img = np.pad(img, ((0, 0), (0, pad)))
    return img.reshape(h, ncols, sw)


def _band_sums(img: np.ndarray, sw: int, ncols: int, cols: np.ndarray | None = None) -> np.ndarray:
    """(H, W) -> (H, ncols) sums over stixel-column bands, or (H, len(cols)) for those bands only.

    Restricting to the bands holding stixels keeps the 3-D step proportional to what was found.
    """
    v = _band_view(img, sw, ncols)
    if cols is not None:
        v = v[:, cols, :]
    return v.sum(axis=2, dtype=np.float64)


def _obstacle_counts(argmax: np.ndarray, sw: int, ncols: int) -> np.ndarray:
    """(H, ncols) number of obstacle pixels per band row (the hot step: the whole image)."""
    mask = argmax == OBSTACLE
    h, w = mask.shape
    if sw == 8 and w % 8 == 0 and mask.flags.c_contiguous:
        # eight bool bytes (0x00 / 0x01) are one uint64 word: its popcount is the band's count
        return np.bitwise_count(mask.view(np.uint64)).astype(np.float64)
    return _band_sums(mask.astype(np.float32), sw, ncols)


def _row_cumsum(band: np.ndarray) -> np.ndarray:
    """(H, n) -> (H + 1, n) cumulative sums over rows with a leading zero row."""
    out = np.zeros((band.shape[0] + 1, band.shape[1]), dtype=np.float64)
    np.cumsum(band, axis=0, out=out[1:])
    return out


def argmax3(probs: np.ndarray) -> np.ndarray:
    """(3, H, W) -> (H, W) uint8 index of the largest channel (ties go to the lower index, as
    ``np.argmax``), about twice as fast as ``probs.argmax(axis=0)`` on a strided first axis."""
    p0, p1, p2 = probs[0], probs[1], probs[2]
    out = np.where(p2 > p0, np.uint8(2), np.uint8(0))
    out[(p1 > p0) & (p1 >= p2)] = 1
    return out


def aligned_obstacle(argmax: np.ndarray, stixel_width: int, obstacle_fraction: float = 0.5) -> np.ndarray:
    """(H, W) class indices -> (H, ceil(W / stixel_width)) bool: the aligned obstacle label.

    Example:
        >>> a = np.full((2, 8), 2); a[0, :3] = 1; a[1, :2] = 1
        >>> aligned_obstacle(a, 4).astype(int).tolist()  # 3/4 and 2/4 obstacle: median holds both
        [[1, 0], [1, 0]]
    """
    h, w = argmax.shape
    ncols = -(-w // stixel_width)
    counts = _obstacle_counts(np.ascontiguousarray(argmax), stixel_width, ncols)
    widths = np.minimum(stixel_width, w - np.arange(ncols) * stixel_width)
    return counts >= obstacle_fraction * widths[None, :]


def uon_stixels(argmax: np.ndarray, disparity: np.ndarray | None, camera: CameraModel | None,
                stixel_width: int = 8, probs: np.ndarray | None = None, *,
                obstacle_fraction: float = 0.5, min_rows: int = 1,
                min_confidence: float = 0.0) -> dict[str, np.ndarray]:
    """UON stixel columns on the grid of ``argmax``.

    Args:
        argmax: (H, W) integer class indices in UON_CLASSES order (0 free, 1 obstacle, 2 background).
        disparity: (H, W) float disparity in px on the same grid, 0 or non-finite = invalid; None
            when no disparity is available (stixels then have disparity 0 and distance inf).
        camera: the rig at this grid's resolution (width W); needed only with a disparity.
        stixel_width: columns per stixel (px); the last stixel of a row may be narrower.
        probs: optional (3, H, W) float probabilities on the same grid.
        obstacle_fraction: share of obstacle pixels in a stixel row that makes the row obstacle
            (0.5 is the median of the paper; lower keeps obstacles narrower than half a stixel).
        min_rows: shortest stixel kept, in rows.
        min_confidence: stixels whose ``confidence`` (below) is lower are dropped (0 keeps all,
            as the paper's argmax-only rule does).

    Returns:
        stixel columns (:func:`services.common.stixels.make_columns`), pixel fields on this grid,
        ``v_bottom`` inclusive, ordered by column then row. ``disparity`` is the mean valid
        disparity (0 if none), ``distance_m`` = fx·B/d (inf if none), ``height_m`` the box height
        in metres at that distance (0 if none), ``n_points`` the obstacle pixels in the box.
        ``confidence`` is the mean p(obstacle) over the box when ``probs`` is given, else the
        fraction of obstacle pixels in it; ``p_uon`` is the mean of p(obstacle) + p(background)
        (the paper's UON confidence, eq. 3) with ``probs``, else equal to ``confidence``.
    """
    argmax = np.asarray(argmax)
    if argmax.ndim != 2 or not np.issubdtype(argmax.dtype, np.integer):
        raise ValueError(f"argmax must be a 2-D integer array, got {argmax.dtype} {argmax.shape}")
    h, w = argmax.shape
    if stixel_width < 1:
        raise ValueError(f"stixel_width must be >= 1, got {stixel_width}")
    if not 0.0 < obstacle_fraction <= 1.0:
        raise ValueError(f"obstacle_fraction must be in (0, 1], got {obstacle_fraction}")
    if not 0.0 <= min_confidence <= 1.0:
        raise ValueError(f"min_confidence must be in [0, 1], got {min_confidence}")
    if disparity is not None:
        disparity = np.asarray(disparity)
        if disparity.shape != (h, w):
            raise ValueError(f"disparity shape {disparity.shape} != argmax shape {(h, w)}")
        if camera is None:
            raise ValueError("a camera model is needed to turn disparity into metres")
        if abs(camera.width - w) > 1:
            raise ValueError(f"camera width {camera.width} != grid width {w}; pass camera.scaled({w})")
    if probs is not None:
        probs = np.asarray(probs)
        if probs.shape != (3, h, w):
            raise ValueError(f"probs shape {probs.shape} != (3, {h}, {w})")

    sw = int(stixel_width)
    ncols = -(-w // sw)
    band_obst = _obstacle_counts(np.ascontiguousarray(argmax), sw, ncols)
    widths = np.minimum(sw, w - np.arange(ncols) * sw)
    aligned = band_obst >= obstacle_fraction * widths[None, :]

    # runs of the aligned label per column: +1 where a run starts, -1 one past where it ends
    padded = np.zeros((h + 2, ncols), dtype=np.int8)
    padded[1:-1] = aligned
    step = np.diff(padded, axis=0).T  # (ncols, h + 1)
    col_s, v_start = np.nonzero(step == 1)
    col_e, v_end = np.nonzero(step == -1)  # both sorted by column, then row: runs pair up in order
    keep = (v_end - v_start) >= max(1, int(min_rows))
    col, v0, v1 = col_s[keep], v_start[keep], v_end[keep]
    n = len(col)
    if n == 0:
        return make_columns(0)

    area = (v1 - v0) * widths[col]
    c_obst = _row_cumsum(band_obst)
    n_obst = c_obst[v1, col] - c_obst[v0, col]
    # per-box sums only over the bands that hold stixels: `k` indexes them
    used, k = np.unique(col, return_inverse=True)

    def box_sums(bands: np.ndarray) -> np.ndarray:
        """(H, len(used)) band sums -> (n,) sums over each stixel's rows."""
        c = _row_cumsum(bands)
        return c[v1, k] - c[v0, k]

    disp_mean = np.zeros(n)
    if disparity is not None:
        d = _band_view(disparity.astype(np.float32, copy=False), sw, ncols)[:, used, :]
        valid = np.isfinite(d) & (d > 0)
        cnt = box_sums(valid.sum(axis=2, dtype=np.float64))
        tot = box_sums(np.where(valid, d, np.float32(0)).sum(axis=2, dtype=np.float64))
        disp_mean = np.divide(tot, cnt, out=np.zeros(n), where=cnt > 0)

    if probs is not None:
        p_obs = box_sums(_band_sums(probs[OBSTACLE], sw, ncols, used)) / area
        p_bg = box_sums(_band_sums(probs[BACKGROUND], sw, ncols, used)) / area
        confidence = p_obs
        p_uon = np.clip(p_obs + p_bg, 0.0, 1.0)
    else:
        confidence = n_obst / area
        p_uon = confidence

    has_d = disp_mean > 0
    distance = np.full(n, np.inf)
    height = np.zeros(n)
    if disparity is not None and has_d.any():
        distance[has_d] = depth_m(disp_mean[has_d], camera)
        height[has_d] = metric_height_m(v1[has_d] - v0[has_d], disp_mean[has_d], camera)

    cols = make_columns(
        n, u=col * sw, width=widths[col], v_top=v0, v_bottom=v1 - 1, disparity=disp_mean,
        distance_m=distance, height_m=height, confidence=confidence, n_points=n_obst.round(),
        p_uon=p_uon, channels=np.full(n, CHANNEL_UON),
    )
    if min_confidence > 0:
        cols = select(cols, cols["confidence"] >= min_confidence)
    return cols
