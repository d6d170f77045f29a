"""Statistics behind the FPHT clustering prior (paper §III-C): the distributions of point count and
height of true- and false-positive FPHT stixels, and the turning point where a true positive
becomes the likelier of the two (the paper found 10 points and 10 cm on Lost and Found).

Fit on data the fusion is not evaluated on (a validation render), then set
``FusionConfig.prior_points_turn`` / ``prior_height_turn_m``.

Example:
    >>> import numpy as np
    >>> crossover(np.array([5.0, 6, 7, 8]), np.array([1.0, 1, 2, 2, 3]), np.array([0.0, 2, 4, 6, 8, 10]))
    4.0
"""

from __future__ import annotations

import numpy as np

POINT_EDGES = np.array([1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 30, 50, 1e9], np.float64)
HEIGHT_EDGES_M = np.array([0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12, 0.15, 0.2, 0.3, 0.5, 1e9], np.float64)


def crossover(tp_values: np.ndarray, fp_values: np.ndarray, edges: np.ndarray) -> float | None:
    """Lower edge of the first bin, past the last bin where false positives are denser, in which
    true positives are denser (densities normalised per class); None without such a bin."""
    tp = np.histogram(np.asarray(tp_values, np.float64), edges)[0].astype(np.float64)
    fp = np.histogram(np.asarray(fp_values, np.float64), edges)[0].astype(np.float64)
    if tp.sum() == 0 or fp.sum() == 0:
        return None
    tp /= tp.sum()
    fp /= fp.sum()
    fp_wins = np.flatnonzero(fp > tp)
    start = int(fp_wins[-1]) + 1 if fp_wins.size else 0
    tp_wins = np.flatnonzero(tp[start:] > fp[start:])
    return float(edges[start + tp_wins[0]]) if tp_wins.size else None


class FphtPriorTally:
    """Collects (n_points, height_m) of FPHT stixels judged TP or FP, frame by frame."""

    def __init__(self) -> None:
        self.tp: list[tuple[float, float]] = []
        self.fp: list[tuple[float, float]] = []

    def add(self, cols: dict, tp: np.ndarray, fp: np.ndarray) -> None:
        pts = np.column_stack([cols["n_points"], cols["height_m"]]).astype(np.float64)
        self.tp.extend(map(tuple, pts[tp]))
        self.fp.extend(map(tuple, pts[fp]))

    def summary(self) -> dict:
        tp = np.asarray(self.tp, np.float64).reshape(-1, 2)
        fp = np.asarray(self.fp, np.float64).reshape(-1, 2)
        return {
            "true_positives": int(len(tp)), "false_positives": int(len(fp)),
            "points_turn": crossover(tp[:, 0], fp[:, 0], POINT_EDGES),
            "height_turn_m": crossover(tp[:, 1], fp[:, 1], HEIGHT_EDGES_M),
            "median_points": {"tp": _median(tp[:, 0]), "fp": _median(fp[:, 0])},
            "median_height_m": {"tp": _median(tp[:, 1]), "fp": _median(fp[:, 1])},
        }


def _median(x: np.ndarray) -> float | None:
    return float(np.median(x)) if x.size else None
