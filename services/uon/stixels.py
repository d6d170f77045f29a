"""UON stixels from the network's argmax image (paper §III-A, Algorithm 1).

1. The argmax image is aligned with the stixel width: within one row of a stixel column the
   obstacle label holds when the median of the obstacle indicator over the column's pixels is
   obstacle, i.e. when at least ``obstacle_fraction`` (0.5 = the median) of them are obstacle.
2. A stixel starts wherever the aligned obstacle label occurs and grows vertically until the label
   changes; a column with two separate obstacle runs yields two stixels.
3. Its 3-D position comes from the mean of the valid disparities (> 0) inside the stixel box.

Everything is vectorised (the argmax is one compiled pass): one pass over the image reduces it to
(H, n_columns) sums, after which each stixel costs a few array lookups.
"""

from __future__ import annotations

import numba
import numpy as np

from proto.messages import CHANNEL_UON, CameraModel
from services.common.geometry import depth_m, metric_height_m
from services.common.stixels import make_columns, select
from services.uon.config import PAPER_STIXELS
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
    for dtype in (np.float32, np.float64, np.uint8):
        _argmax3(np.zeros((3, 1, 1), dtype))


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


class _Boxes:
    """Sums over the stixel boxes, computed only over the bands that hold stixels (keeps the 3-D
    step proportional to what was found)."""

    def __init__(self, col: np.ndarray, v0: np.ndarray, v1: np.ndarray, sw: int, ncols: int) -> None:
        self.v0, self.v1, self.sw, self.ncols = v0, v1, sw, ncols
        self.used, self.k = np.unique(col, return_inverse=True)  # `k` indexes the used bands

    def sums(self, bands: np.ndarray) -> np.ndarray:
        """(H, len(used)) band sums -> (n,) sums over each stixel's rows."""
        c = _row_cumsum(bands)
        return c[self.v1, self.k] - c[self.v0, self.k]

    def image_sums(self, img: np.ndarray) -> np.ndarray:
        """(n,) sums of an (H, W) image over each stixel box."""
        return self.sums(_band_sums(img, self.sw, self.ncols, self.used))

    def confidences(self, probs: np.ndarray, area: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,) mean p(obstacle) and mean p(obstacle) + p(background) (eq. 3) over each box."""
        p_obs = self.image_sums(probs[OBSTACLE]) / area
        p_bg = self.image_sums(probs[BACKGROUND]) / area
        return p_obs, np.clip(p_obs + p_bg, 0.0, 1.0)

    def mean_disparity(self, disparity: np.ndarray) -> np.ndarray:
        """(n,) mean of the valid (finite, > 0) disparities in each box, 0 where there is none."""
        d = _band_view(disparity.astype(np.float32, copy=False), self.sw, self.ncols)[:, self.used, :]
        valid = np.isfinite(d) & (d > 0)
        cnt = self.sums(valid.sum(axis=2, dtype=np.float64))
        tot = self.sums(np.where(valid, d, np.float32(0)).sum(axis=2, dtype=np.float64))
        return np.divide(tot, cnt, out=np.zeros(len(cnt)), where=cnt > 0)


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
                min_confidence: float = PAPER_STIXELS["min_confidence"]) -> dict[str, np.ndarray]:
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
    argmax, disparity, probs = _check_inputs(argmax, disparity, camera, stixel_width, probs,
                                             obstacle_fraction, min_confidence)
    sw = int(stixel_width)
    ncols = -(-argmax.shape[1] // sw)
    band_obst, widths, aligned = _aligned(argmax, sw, obstacle_fraction)
    col, v0, v1 = _runs(aligned, min_rows)
    n = len(col)
    if n == 0:
        return make_columns(0)

    area = (v1 - v0) * widths[col]
    c_obst = _row_cumsum(band_obst)
    n_obst = c_obst[v1, col] - c_obst[v0, col]
    boxes = _Boxes(col, v0, v1, sw, ncols)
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
