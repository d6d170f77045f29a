"""The paper's object-level metric (Ramos et al. §IV-B, DESIGN §4) as pure functions.

A stixel is judged against the label image of its frame (Lost and Found ``labelIds``: 0 background,
1 free space, >= 2 an obstacle class) and the instance image (``instanceIds``: class·1000 + index,
0 none). Stixel coordinates are in the label image's pixels, ``v_bottom`` inclusive, ``u + width``
exclusive.

* **false positive**: more than ``fp_overlap`` (50 %) of the stixel's area lies on labelled free
  space, where free space within ``ignore_band_deg`` (0.25°, 10 px at 2048 px wide) of a ground-truth
  obstacle does not count (foreground fattening is acceptable);
* **true positive**: more than ``tp_overlap`` (50 %) of the stixel's area lies on obstacle pixels;
  it is credited to the instance holding most of those pixels;
* an instance is **detected** when at least one true positive is credited to it (the paper's
  optimistic reading: one stixel suffices, more do not count twice);
* everything else (background, the ignore band, a mixture) is neither.

Example:
    >>> import numpy as np
    >>> from services.common.stixels import make_columns
    >>> labels = np.ones((20, 40), np.uint8); labels[10:20, 10:20] = 2
    >>> inst = np.zeros((20, 40), np.int32); inst[10:20, 10:20] = 2001
    >>> cols = make_columns(2, u=[10, 30], width=[8, 8], v_top=[10, 10], v_bottom=[19, 19])
    >>> m = match_frame(cols, labels, inst, band_px=2)
    >>> m.tp.tolist(), m.fp.tolist(), sorted(m.detected)
    ([True, False], [False, True], [2001])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

FREE_SPACE = 1
FIRST_OBSTACLE = 2


@dataclass(frozen=True)
class MetricConfig:
    fp_overlap: float = 0.5  # fraction of the stixel on (unignored) free space above which it is an FP
    tp_overlap: float = 0.5  # fraction of the stixel on obstacle pixels above which it is a TP
    ignore_band_deg: float = 0.25  # free space this close to an obstacle is ignored (0.25° = 10 px at 2048)


def ignore_band_px(fx_px: float, band_deg: float = 0.25) -> float:
    """Width in pixels of an angular band for a camera of focal length ``fx_px``.

    Example:
        >>> round(ignore_band_px(2268.36), 1)  # the Lost and Found rig at 2048 px
        9.9
    """
    if fx_px <= 0:
        raise ValueError(f"fx_px must be positive, got {fx_px}")
    return float(fx_px * math.tan(math.radians(band_deg)))


def _check_images(labels: np.ndarray, instances: np.ndarray | None) -> None:
    if labels.ndim != 2:
        raise ValueError(f"labels must be (H, W), got shape {labels.shape}")
    if instances is not None and instances.shape != labels.shape:
        raise ValueError(f"instances shape {instances.shape} != labels shape {labels.shape}")


def evaluation_masks(labels: np.ndarray, band_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(free space that counts, obstacle) boolean masks, both (H, W).

    Free space within ``band_px`` (Euclidean) of any obstacle pixel is removed from the first mask.
    """
    _check_images(labels, None)
    obstacle = labels >= FIRST_OBSTACLE
    free = labels == FREE_SPACE
    if band_px > 0 and obstacle.any():
        # distance of every pixel to the nearest obstacle pixel
        dist = cv2.distanceTransform((~obstacle).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        free &= dist > band_px
    return free, obstacle


def _integral(mask: np.ndarray) -> np.ndarray:
    return cv2.integral(mask.astype(np.uint8), sdepth=cv2.CV_32S)


def _rect_sums(ii: np.ndarray, u0, u1, v0, v1) -> np.ndarray:
    return ii[v1, u1] - ii[v0, u1] - ii[v1, u0] + ii[v0, u0]


@dataclass
class FrameMatch:
    """Outcome of one frame: per-stixel flags and the instances found."""

    tp: np.ndarray  # (n,) bool
    fp: np.ndarray  # (n,) bool
    instance: np.ndarray  # (n,) int64: instance credited to each TP stixel, 0 elsewhere
    free_fraction: np.ndarray  # (n,) float: share of the stixel on counted free space
    obstacle_fraction: np.ndarray  # (n,) float: share of the stixel on obstacle pixels
    detected: set[int] = field(default_factory=set)

    @property
    def n_fp(self) -> int:
        return int(self.fp.sum())


def stixel_rects(cols: dict[str, np.ndarray], shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Stixel rectangles clipped to an image of ``shape`` as half-open (u0, u1, v0, v1) int arrays."""
    h, w = shape
    u0 = np.clip(np.asarray(cols["u"], np.int64), 0, w)
    u1 = np.clip(np.asarray(cols["u"], np.int64) + np.asarray(cols["width"], np.int64), 0, w)
    v0 = np.clip(np.asarray(cols["v_top"], np.int64), 0, h)
    v1 = np.clip(np.asarray(cols["v_bottom"], np.int64) + 1, 0, h)
    return u0, np.maximum(u1, u0), v0, np.maximum(v1, v0)


class FrameTruth:
    """One frame's label images prepared for judging any number of stixel sets (the masks and
    their integral images are computed once)."""

    def __init__(self, labels: np.ndarray, instances: np.ndarray, band_px: float,
                 cfg: MetricConfig = MetricConfig()) -> None:
        _check_images(labels, instances)
        self.shape = labels.shape
        self.instances = instances
        self.cfg = cfg
        free, self.obstacle = evaluation_masks(labels, band_px)
        self._ii_free = _integral(free)
        self._ii_obst = _integral(self.obstacle)

    def instance_ids(self) -> set[int]:
        """The instances a stixel can be credited to (those with obstacle pixels)."""
        ids = self.instances[self.obstacle]
        return {int(k) for k in np.unique(ids[ids > 0])}

    def match(self, cols: dict[str, np.ndarray]) -> FrameMatch:
        """Judge the stixels ``cols`` (label-image pixels)."""
        u0, u1, v0, v1 = stixel_rects(cols, self.shape)
        area = ((u1 - u0) * (v1 - v0)).astype(np.float64)
        some = area > 0
        denom = np.maximum(area, 1)
        free_frac = np.where(some, _rect_sums(self._ii_free, u0, u1, v0, v1) / denom, 0.0)
        obst_frac = np.where(some, _rect_sums(self._ii_obst, u0, u1, v0, v1) / denom, 0.0)
        tp = some & (obst_frac > self.cfg.tp_overlap)
        fp = some & (free_frac > self.cfg.fp_overlap) & ~tp
        credited = np.zeros(len(area), np.int64)
        for i in np.flatnonzero(tp):
            box = (slice(v0[i], v1[i]), slice(u0[i], u1[i]))
            ids = self.instances[box][self.obstacle[box]]
            ids = ids[ids > 0]
            if ids.size:
                uniq, counts = np.unique(ids, return_counts=True)
                credited[i] = int(uniq[np.argmax(counts)])
        return FrameMatch(tp=tp, fp=fp, instance=credited, free_fraction=free_frac, obstacle_fraction=obst_frac,
                          detected={int(k) for k in credited[credited > 0]})


def match_frame(cols: dict[str, np.ndarray], labels: np.ndarray, instances: np.ndarray,
                band_px: float, cfg: MetricConfig = MetricConfig()) -> FrameMatch:
    """Judge the stixels ``cols`` (label-image pixels) of one frame.

    Args:
        cols: stixel columns (``u``, ``width``, ``v_top``, ``v_bottom`` used).
        labels: (H, W) uint8 label ids.
        instances: (H, W) int instance ids (class·1000 + index, 0 none).
        band_px: width of the ignore band around obstacles, pixels (see :func:`ignore_band_px`).
    """
    return FrameTruth(labels, instances, band_px, cfg).match(cols)


def instance_distance_m(disparity_px: np.ndarray, mask: np.ndarray, fx_px: float, baseline_m: float,
                        max_mean_dev_px: float = 1.0) -> tuple[float, bool]:
    """Ground-truth distance of an instance from the disparity inside it (paper §IV-A).

    Returns ``(distance_m, reliable)``: the median valid disparity gives the distance; it is
    *reliable* when the mean disparity deviates from the median by less than ``max_mean_dev_px``.
    ``(inf, False)`` when the instance has no valid disparity.
    """
    d = np.asarray(disparity_px)[np.asarray(mask, bool)]
    d = d[np.isfinite(d) & (d > 0)]
    if d.size == 0:
        return math.inf, False
    med = float(np.median(d))
    return fx_px * baseline_m / med, abs(float(d.mean()) - med) < max_mean_dev_px
