"""UON stixels from the network's argmax image (paper §III-A, Algorithm 1).

1. The argmax image is aligned with the stixel width: within one row of a stixel column the
   obstacle label holds when the median of the obstacle indicator over the column's pixels is
   obstacle, i.e. when at least ``obstacle_fraction`` (0.5 = the median) of them are obstacle.
2. A stixel starts wherever the aligned obstacle label occurs and grows vertically until the label
   changes; a column with two separate obstacle runs yields two stixels.
3. With a disparity and ``upright_penalty_px2``, its rows are cut to the part that stands upright
   (:mod:`services.uon.upright_rows`): the network's blob often runs up the road behind an obstacle.
4. Its 3-D position comes from the mean of the valid disparities (> 0) inside the stixel box.

One pass over the image reduces it to (H, n_columns) obstacle counts (the argmax is one compiled
pass); the stixels' confidences and disparities are then summed over their own boxes only.
"""

from __future__ import annotations

import numba
import numpy as np

from proto.messages import CHANNEL_UON, CameraModel
from services.common.geometry import depth_m, metric_height_m, road_slant
from services.common.stixels import make_columns, select
from services.uon.config import PAPER_STIXELS
from services.uon.labels import BACKGROUND, OBSTACLE
from services.uon.upright_rows import upright_rows


def _band_view(img: np.ndarray, sw: int, ncols: int) -> np.ndarray:
    """(H, W) -> (H, ncols, sw) view (a zero-padded copy when W is not a multiple of sw)."""
    h, w = img.shape
    pad = ncols * sw - w
    if pad:
        img = np.pad(img, ((0, 0), (0, pad)))
    return img.reshape(h, ncols, sw)


def _band_sums(img: np.ndarray, sw: int, ncols: int) -> np.ndarray:
    """(H, W) -> (H, ncols) sums over stixel-column bands."""
    return _band_view(img, sw, ncols).sum(axis=2, dtype=np.float64)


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


@numba.njit(cache=True)
def _argmax3(probs):
    _, h, w = probs.shape
    out = np.empty((h, w), np.uint8)
    for r in range(h):
        for c in range(w):
            best, k = probs[0, r, c], 0
            if probs[1, r, c] > best:
                best, k = probs[1, r, c], 1
            if probs[2, r, c] > best:
                k = 2
            out[r, c] = k
    return out


def argmax3(probs: np.ndarray) -> np.ndarray:
    """(3, H, W) -> (H, W) uint8 index of the largest channel (ties go to the lower index, as
    ``np.argmax``). One compiled pass: on a 2048×1024 heat map 1.1 ms, against 24 ms for the
    numpy masks it replaces and more for ``probs.argmax(axis=0)`` on the strided first axis."""
    probs = np.asarray(probs)
    if probs.ndim != 3 or probs.shape[0] != 3:
        raise ValueError(f"probs must be (3, H, W), got {probs.shape}")
    return _argmax3(probs)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel for the heat maps' dtypes before the first frame."""
    box = np.zeros(1, np.int64), np.ones(1, np.int64)
    for dtype in (np.float32, np.float64, np.uint8):
        _argmax3(np.zeros((3, 1, 1), dtype))
        _box_sums(np.zeros((1, 1), dtype), *box, *box)
    _box_valid_means(np.zeros((1, 1), np.float32), *box, *box)


def _aligned(argmax: np.ndarray, sw: int, obstacle_fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, ncols) obstacle counts per band row, (ncols,) band widths, (H, ncols) aligned label."""
    w = argmax.shape[1]
    ncols = -(-w // sw)
    counts = _obstacle_counts(np.ascontiguousarray(argmax), sw, ncols)
    widths = np.minimum(sw, w - np.arange(ncols) * sw)
    return counts, widths, counts >= obstacle_fraction * widths[None, :]


def aligned_obstacle(argmax: np.ndarray, stixel_width: int,
                     obstacle_fraction: float = PAPER_STIXELS["obstacle_fraction"]) -> np.ndarray:
    """(H, W) class indices -> (H, ceil(W / stixel_width)) bool: the aligned obstacle label.

    Example:
        >>> a = np.full((2, 8), 2); a[0, :3] = 1; a[1, :2] = 1
        >>> aligned_obstacle(a, 4).astype(int).tolist()  # 3/4 and 2/4 obstacle: median holds both
        [[1, 0], [1, 0]]
    """
    return _aligned(argmax, stixel_width, obstacle_fraction)[2]


def _check_inputs(argmax, disparity, camera, stixel_width, probs, obstacle_fraction, min_confidence):
    """The inputs of :func:`uon_stixels` as arrays, or a ValueError naming what is wrong."""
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

    return argmax, disparity, probs


def _runs(aligned: np.ndarray, min_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of the aligned label per column, at least ``min_rows`` long: (column, first row,
    one past the last row), ordered by column then row."""
    h, ncols = aligned.shape
    # +1 where a run starts, -1 one past where it ends
    padded = np.zeros((h + 2, ncols), dtype=np.int8)
    padded[1:-1] = aligned
    step = np.diff(padded, axis=0).T  # (ncols, h + 1)
    col_s, v_start = np.nonzero(step == 1)
    _, v_end = np.nonzero(step == -1)  # both sorted by column, then row: runs pair up in order
    keep = (v_end - v_start) >= max(1, int(min_rows))
    return col_s[keep], v_start[keep], v_end[keep]


@numba.njit(cache=True)
def _box_sums(img, v0, v1, u0, u1):
    """(n,) float64 sums of img over the boxes rows v0 … v1 − 1, columns u0 … u1 − 1."""
    out = np.zeros(v0.shape[0])
    for i in range(v0.shape[0]):
        s = 0.0
        for r in range(v0[i], v1[i]):
            for c in range(u0[i], u1[i]):
                s += img[r, c]
        out[i] = s
    return out


@numba.njit(cache=True)
def _box_valid_means(d, v0, v1, u0, u1):
    """(n,) mean of the valid (finite, > 0) values of d in each box, 0 where there is none."""
    out = np.zeros(v0.shape[0])
    for i in range(v0.shape[0]):
        s, k = 0.0, 0
        for r in range(v0[i], v1[i]):
            for c in range(u0[i], u1[i]):
                x = d[r, c]
                if np.isfinite(x) and x > 0:
                    s += x
                    k += 1
        if k:
            out[i] = s / k
    return out


class _Boxes:
    """Sums over the stixel boxes, one compiled loop over each box's own pixels (the work follows
    what was found, not the image)."""

    def __init__(self, col: np.ndarray, v0: np.ndarray, v1: np.ndarray, sw: int, width: int) -> None:
        self.v0, self.v1 = v0.astype(np.int64), v1.astype(np.int64)
        self.u0 = (col * sw).astype(np.int64)
        self.u1 = np.minimum(self.u0 + sw, width)

    def image_sums(self, img: np.ndarray) -> np.ndarray:
        """(n,) sums of an (H, W) image over each stixel box."""
        return _box_sums(np.ascontiguousarray(img), self.v0, self.v1, self.u0, self.u1)

    def confidences(self, probs: np.ndarray, area: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,) mean p(obstacle) and mean p(obstacle) + p(background) (eq. 3) over each box."""
        p_obs = self.image_sums(probs[OBSTACLE]) / area
        p_bg = self.image_sums(probs[BACKGROUND]) / area
        return p_obs, np.clip(p_obs + p_bg, 0.0, 1.0)

    def mean_disparity(self, disparity: np.ndarray) -> np.ndarray:
        """(n,) mean of the valid (finite, > 0) disparities in each box, 0 where there is none."""
        return _box_valid_means(np.ascontiguousarray(disparity, np.float32), self.v0, self.v1, self.u0, self.u1)


def _metric(disp_mean: np.ndarray, rows: np.ndarray, camera: CameraModel | None) -> tuple[np.ndarray, np.ndarray]:
    """(distance_m, height_m) of boxes ``rows`` tall at ``disp_mean``; inf and 0 without a camera
    or a disparity."""
    has_d = disp_mean > 0
    distance = np.full(len(disp_mean), np.inf)
    height = np.zeros(len(disp_mean))
    if camera is not None and has_d.any():
        distance[has_d] = depth_m(disp_mean[has_d], camera)
        height[has_d] = metric_height_m(rows[has_d], disp_mean[has_d], camera)
    return distance, height


def uon_stixels(argmax: np.ndarray, disparity: np.ndarray | None, camera: CameraModel | None,
                stixel_width: int = PAPER_STIXELS["stixel_width"], probs: np.ndarray | None = None, *,
                obstacle_fraction: float = PAPER_STIXELS["obstacle_fraction"],
                min_rows: int = PAPER_STIXELS["min_rows"],
                min_confidence: float = PAPER_STIXELS["min_confidence"],
                upright_penalty_px2: float | None = None) -> dict[str, np.ndarray]:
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
        upright_penalty_px2: with a disparity, each stixel's rows are cut to its upright part,
            λ px² per side cut off (:func:`services.uon.upright_rows.upright_rows`); None = the
            label runs as they are (the paper).

    Returns:
        stixel columns (:func:`services.common.stixels.make_columns`), pixel fields on this grid,
        ``v_bottom`` inclusive, ordered by column then row. ``disparity`` is the mean valid
        disparity (0 if none), ``distance_m`` = fx·B/d (inf if none), ``height_m`` the box height
        in metres at that distance (0 if none), ``n_points`` the obstacle pixels in the box.
        ``confidence`` is the mean p(obstacle) over the box when ``probs`` is given, else the
        fraction of obstacle pixels in it; ``p_uon`` is the mean of p(obstacle) + p(background)
        (the paper's UON confidence, eq. 3) with ``probs``, else equal to ``confidence``.
    """
    argmax, disparity, probs = _check_inputs(argmax, disparity, camera, stixel_width, probs,
                                             obstacle_fraction, min_confidence)
    sw = int(stixel_width)
    band_obst, widths, aligned = _aligned(argmax, sw, obstacle_fraction)
    col, v0, v1 = _runs(aligned, min_rows)
    n = len(col)
    if n == 0:
        return make_columns(0)
    boxes = _Boxes(col, v0, v1, sw, argmax.shape[1])
    if upright_penalty_px2 is not None and disparity is not None:
        boxes.v0, boxes.v1 = upright_rows(disparity, boxes.v0, boxes.v1, boxes.u0, boxes.u1, road_slant(camera),
                                          min_rows, upright_penalty_px2)
        v0, v1 = boxes.v0, boxes.v1

    area = (v1 - v0) * widths[col]
    c_obst = _row_cumsum(band_obst)
    n_obst = c_obst[v1, col] - c_obst[v0, col]
    disp_mean = np.zeros(n) if disparity is None else boxes.mean_disparity(disparity)
    confidence, p_uon = (n_obst / area,) * 2 if probs is None else boxes.confidences(probs, area)
    distance, height = _metric(disp_mean, v1 - v0, camera if disparity is not None else None)

    cols = make_columns(
        n, u=col * sw, width=widths[col], v_top=v0, v_bottom=v1 - 1, disparity=disp_mean,
        distance_m=distance, height_m=height, confidence=confidence, n_points=n_obst.round(),
        p_uon=p_uon, channels=np.full(n, CHANNEL_UON),
    )
    if min_confidence > 0:
        cols = select(cols, cols["confidence"] >= min_confidence)
    return cols
