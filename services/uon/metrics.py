"""Validation metrics of the UON network (pure numpy).

- :class:`PixelMetrics` accumulates a confusion matrix (per-class IoU) and score histograms for
  the obstacle-vs-free-space average precision over many frames without keeping the pixels.
- :func:`object_counts` is a light object-level check of UON stixels on one frame, following the
  paper's rules (§IV-B) closely enough to pick checkpoints and architectures; the evaluation of
  record is ``lostcargo eval``.
"""

from __future__ import annotations

import cv2
import numpy as np

from proto.messages import UON_CLASSES
from services.uon.labels import FREE, OBSTACLE

_BINS = 1000


class PixelMetrics:
    """Accumulates per-class IoU and obstacle-vs-free-space AP over frames."""

    def __init__(self) -> None:
        self.confusion = np.zeros((3, 3), dtype=np.int64)  # [truth, prediction]
        self.hist_pos = np.zeros(_BINS, dtype=np.int64)  # p(obstacle) histogram on obstacle pixels
        self.hist_neg = np.zeros(_BINS, dtype=np.int64)  # ... on free-space pixels

    def add(self, probs: np.ndarray, classes: np.ndarray) -> None:
        """probs (3, H, W) float, classes (H, W) uint8 UON class indices of the truth."""
        if probs.shape[0] != 3 or probs.shape[1:] != classes.shape:
            raise ValueError(f"probs {probs.shape} do not match classes {classes.shape}")
        pred = probs.argmax(axis=0)
        self.confusion += np.bincount(classes.ravel().astype(np.int64) * 3 + pred.ravel(),
                                      minlength=9).reshape(3, 3)
        bins = np.clip((probs[OBSTACLE] * _BINS).astype(np.int64), 0, _BINS - 1)
        self.hist_pos += np.bincount(bins[classes == OBSTACLE], minlength=_BINS)
        self.hist_neg += np.bincount(bins[classes == FREE], minlength=_BINS)

    def iou(self) -> dict[str, float]:
        c = self.confusion
        inter = np.diag(c).astype(np.float64)
        union = c.sum(0) + c.sum(1) - np.diag(c)
        return {name: float(inter[i] / union[i]) if union[i] else float("nan") for i, name in enumerate(UON_CLASSES)}

    def average_precision(self) -> float:
        """AP of p(obstacle) separating obstacle from free-space pixels (step-wise PR integral)."""
        tp = np.cumsum(self.hist_pos[::-1])
        fp = np.cumsum(self.hist_neg[::-1])
        n_pos = tp[-1] if len(tp) else 0
        if n_pos == 0:
            return float("nan")
        precision = tp / np.maximum(tp + fp, 1)
        recall = tp / n_pos
        d_recall = np.diff(np.concatenate([[0.0], recall]))
        return float(np.sum(precision * d_recall))

    def summary(self) -> dict[str, float]:
        iou = self.iou()
        out = {f"iou_{k}": v for k, v in iou.items()}
        out["miou"] = float(np.nanmean(list(iou.values())))
        out["ap_obstacle_vs_free"] = self.average_precision()
        return out


def object_counts(cols: dict[str, np.ndarray], classes: np.ndarray, instances: np.ndarray,
                  ignore_band_px: int) -> dict[str, int]:
    """Detections of one frame: stixels (on the grid of ``classes``) against the ground truth.

    A stixel is a true positive when more than half of it lies on obstacle pixels, a false
    positive when more than half lies on free space outside a band of ``ignore_band_px`` around
    the obstacles. An instance (id in ``instances``, 0 = none) is detected when a true-positive
    stixel has most of its obstacle pixels on it.

    Returns counts: instances, detected, stixels, false_positives.
    """
    ids = np.unique(instances[(instances > 0) & (classes == OBSTACLE)])
    obstacle = classes == OBSTACLE
    free = classes == FREE
    if ignore_band_px > 0 and obstacle.any():
        k = 2 * ignore_band_px + 1
        band = cv2.dilate(obstacle.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
        free = free & ~band
    detected: set[int] = set()
    fps = 0
    for u, w, v0, v1 in zip(cols["u"], cols["width"], cols["v_top"], cols["v_bottom"]):
        box = (slice(v0, v1 + 1), slice(u, u + w))
        area = (v1 + 1 - v0) * w
        on_obst = obstacle[box]
        if on_obst.sum() * 2 > area:
            inst = instances[box][on_obst]
            inst = inst[inst > 0]
            if inst.size:
                vals, cnt = np.unique(inst, return_counts=True)
                detected.add(int(vals[np.argmax(cnt)]))
        elif free[box].sum() * 2 > area:
            fps += 1
    return {"instances": int(len(ids)), "detected": int(len(detected & set(ids.tolist()))),
            "stixels": int(len(cols["u"])), "false_positives": fps}
