"""Pixel-level figures of an obstacle score in the style of the road-anomaly benchmarks
(SegmentMeIfYouCan, LostAndFound-NoKnown track): average precision (AP) and the false positive
rate at 95 % true positive rate (FPR95), on free-space ∪ obstacle pixels only (background and
unlabelled pixels do not count).

Scores are accumulated into a fixed histogram per class, so any number of frames costs
``2 × bins`` counters; with 1000 bins the AP equals the exact one for scores quantised to 1/1000
(the bus carries heat maps as uint8 anyway).

Example:
    >>> import numpy as np
    >>> labels = np.array([[1, 1, 2, 2]], np.uint8)
    >>> acc = PixelTally(bins=100)
    >>> acc.add(np.array([[0.1, 0.2, 0.8, 0.9]]), labels)
    >>> s = acc.summary(); s["ap"], s["fpr_at_95_tpr"]
    (1.0, 0.0)
"""

from __future__ import annotations

import numpy as np

from services.eval.metric import FIRST_OBSTACLE, FREE_SPACE


class PixelTally:
    def __init__(self, bins: int = 1000) -> None:
        if bins < 2:
            raise ValueError(f"bins must be >= 2, got {bins}")
        self.bins = bins
        self.pos = np.zeros(bins, np.int64)
        self.neg = np.zeros(bins, np.int64)

    def add(self, score: np.ndarray, labels: np.ndarray) -> None:
        """Add one frame: ``score`` (H, W) in [0, 1] (higher = obstacle), ``labels`` (H, W) label ids."""
        if score.shape != labels.shape:
            raise ValueError(f"score shape {score.shape} != labels shape {labels.shape}")
        idx = np.clip((np.asarray(score, np.float64) * self.bins).astype(np.int64), 0, self.bins - 1)
        self.pos += np.bincount(idx[labels >= FIRST_OBSTACLE], minlength=self.bins)
        self.neg += np.bincount(idx[labels == FREE_SPACE], minlength=self.bins)

    def summary(self) -> dict:
        """``ap``, ``fpr_at_95_tpr``, pixel counts; ``None`` figures where a class has no pixels."""
        n_pos, n_neg = int(self.pos.sum()), int(self.neg.sum())
        out = {"obstacle_pixels": n_pos, "free_space_pixels": n_neg, "ap": None, "fpr_at_95_tpr": None}
        if n_pos == 0 or n_neg == 0:
            return out
        # thresholds from the highest bin down: everything in bins >= k is called obstacle
        tp = np.cumsum(self.pos[::-1])
        fp = np.cumsum(self.neg[::-1])
        recall = tp / n_pos
        precision = tp / np.maximum(tp + fp, 1)
        d_recall = np.diff(np.concatenate([[0.0], recall]))
        out["ap"] = float(np.sum(d_recall * precision))
        k = int(np.searchsorted(recall, 0.95 - 1e-12))  # first threshold reaching 95 % TPR
        out["fpr_at_95_tpr"] = float(fp[min(k, len(fp) - 1)] / n_neg)
        return out
