"""Accumulators that turn per-frame matches into Table I figures, curves over distance / height,
and the detection-rate / false-positive curve over the confidence threshold (Fig. 6).

All are plain objects fed one frame at a time, so an evaluation never holds more than a frame.

Example:
    >>> import numpy as np
    >>> from services.eval.metric import FrameMatch
    >>> t = MethodTally()
    >>> m = FrameMatch(tp=np.array([True]), fp=np.array([False]), instance=np.array([7]),
    ...                free_fraction=np.zeros(1), obstacle_fraction=np.ones(1), detected={7})
    >>> t.add(m, [GtObject(7, 12.0, 0.2, 30.0), GtObject(8, 60.0, 0.1, 4.0)])
    >>> t.summary()["detection_rate"], t.summary()["fp_per_frame"]
    (0.5, 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.eval.metric import FrameMatch

# Bins of Figs. 4 and 5: distance in metres (test set 5-110 m) and object height in image pixels.
DISTANCE_BINS_M = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, float("inf"))
HEIGHT_BINS_PX = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 100.0, float("inf"))


@dataclass(frozen=True)
class GtObject:
    """What the metric needs to know about a ground-truth instance."""

    instance_id: int
    distance_m: float
    height_m: float
    height_px: float  # in the label image's pixels


def _binned(values: np.ndarray, hits: np.ndarray, edges, unit: str) -> list[dict]:
    """Per-bin and cumulative detection rates; bin bounds named ``min_<unit>``, ``max_<unit>``."""
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (values >= lo) & (values < hi)
        n = int(sel.sum())
        cum = values < hi
        above = values >= lo
        out.append({
            f"min_{unit}": float(lo),
            f"max_{unit}": _json_float(hi),
            "objects": n,
            "detection_rate": float(hits[sel].mean()) if n else None,
            # integrated rates: every object up to the bin's upper edge (Fig. 4 solid curve) and every
            # object from the bin's lower edge on (Fig. 5: "objects beyond 20 px")
            "objects_cumulative": int(cum.sum()),
            "detection_rate_cumulative": float(hits[cum].mean()) if cum.any() else None,
            "objects_from": int(above.sum()),
            "detection_rate_from": float(hits[above].mean()) if above.any() else None,
        })
    return out


def _json_float(x: float):
    return None if not np.isfinite(x) else float(x)


def frame_resamples(frame: np.ndarray, frames: int, *values: np.ndarray, resamples: int = 2000,
                    seed: int = 0) -> tuple[np.ndarray, list[np.ndarray]]:
    """Whole frames drawn with replacement, ``resamples`` times ``frames`` of them: per draw the number
    of objects and, per ``values`` array (one entry per object), its sum over the drawn objects.
    ``frame``: each object's frame index. Objects of one frame share its scene, so they travel together."""
    pick = np.random.default_rng(seed).integers(0, frames, (resamples, frames))
    total = np.bincount(frame, minlength=frames).astype(np.float64)[pick].sum(axis=1)
    sums = [np.bincount(frame, weights=np.asarray(v, np.float64), minlength=frames)[pick].sum(axis=1) for v in values]
    return total, sums


def detection_interval(hits: np.ndarray, frame: np.ndarray, frames: int, resamples: int = 2000,
                       seed: int = 0) -> list[float] | None:
    """95 % interval of the detection rate, resampling whole frames (:func:`frame_resamples`); None
    without objects.

    Example: 2 of 4 objects found, two frames: the rate of one frame or the other or both.
        >>> detection_interval(np.array([1, 1, 0, 0], bool), np.array([0, 0, 1, 1]), 2)
        [0.0, 1.0]
    """
    if hits.size == 0 or frames == 0:
        return None
    n, (found,) = frame_resamples(frame, frames, hits, resamples=resamples, seed=seed)
    lo, hi = np.nanpercentile(np.where(n > 0, found / np.maximum(n, 1), np.nan), [2.5, 97.5])
    return [float(lo), float(hi)]


class MethodTally:
    """Table I row of one method: detection rate, FP per frame, share of frames with an FP."""

    def __init__(self) -> None:
        self.frames = 0
        self.fp_total = 0
        self.frames_with_fp = 0
        self._dist: list[float] = []
        self._hpx: list[float] = []
        self._hit: list[bool] = []
        self._frame: list[int] = []  # the frame of each object (the interval resamples frames)
        self._id: list[int] = []

    def add(self, match: FrameMatch, objects: list[GtObject]) -> None:
        self.frames += 1
        self.fp_total += match.n_fp
        self.frames_with_fp += int(match.n_fp > 0)
        for o in objects:
            self._dist.append(o.distance_m)
            self._hpx.append(o.height_px)
            self._hit.append(o.instance_id in match.detected)
            self._frame.append(self.frames - 1)
            self._id.append(int(o.instance_id))

    @property
    def objects(self) -> int:
        return len(self._hit)

    def summary(self) -> dict:
        hits = np.asarray(self._hit, bool)
        dist = np.asarray(self._dist, np.float64)
        hpx = np.asarray(self._hpx, np.float64)
        return {
            "detection_rate": float(hits.mean()) if hits.size else 0.0,
            "fp_per_frame": self.fp_total / self.frames if self.frames else 0.0,
            "frames_with_fp": self.frames_with_fp / self.frames if self.frames else 0.0,
            "objects": int(hits.size),
            "detected": int(hits.sum()),
            "detection_rate_ci95": detection_interval(hits, np.asarray(self._frame, np.int64), self.frames),
            # every instance's outcome, [frame index, instance id, 0/1]: what a comparison of two reports
            # on the same scenes pairs (services.eval.paired)
            "instance_hits": [[f, i, int(h)] for f, i, h in zip(self._frame, self._id, self._hit)],
            "false_positives": int(self.fp_total),
            "by_distance": _binned(dist, hits, DISTANCE_BINS_M, "m"),
            "by_height_px": _binned(hpx, hits, HEIGHT_BINS_PX, "px"),
        }


class ThresholdSweep:
    """Detection rate and FP per frame of a confidence-scored method over a range of thresholds.

    Per frame it keeps, for every ground-truth object, the best confidence of a true positive
    credited to it, and the confidences of the false positives; a threshold then decides both.
    """

    def __init__(self) -> None:
        self.frames = 0
        self._obj_best: list[float] = []
        self._fp_conf: list[np.ndarray] = []

    def add(self, match: FrameMatch, confidence: np.ndarray, objects: list[GtObject]) -> None:
        conf = np.asarray(confidence, np.float64)
        if conf.shape != match.tp.shape:
            raise ValueError(f"confidence has {conf.shape} entries, the match {match.tp.shape}")
        self.frames += 1
        for o in objects:
            sel = match.tp & (match.instance == o.instance_id)
            self._obj_best.append(float(conf[sel].max()) if sel.any() else -np.inf)
        self._fp_conf.append(conf[match.fp])

    def prior_curve(self, priors, p_thresh: float, base_prior: float) -> list[dict]:
        """The same figures over the obstacle prior p_UOpr at a fixed ``p_thresh`` (paper Fig. 6).

        Eqs. 1-2 add logit(p_UOpr) to the log-odds of the cues, so confidences recorded under
        ``base_prior`` reach ``p_thresh`` under prior π exactly when they reach
        ``σ(logit(p_thresh) - logit(π) + logit(base_prior))``.
        """
        logit = lambda p: np.log(p / (1.0 - p))  # noqa: E731
        out = []
        for prior in priors:
            t = 1.0 / (1.0 + np.exp(-(logit(p_thresh) - logit(prior) + logit(base_prior))))
            row = self.curve([t])[0]
            row.pop("p_thresh")
            out.append({"p_prior": float(prior), **row})
        return out

    def within_fp(self, fp_target: float) -> dict:
        """The lowest threshold whose false positives per frame stay at or below ``fp_target``,
        found exactly (just above the FP confidence that would break the budget), and the
        figures there."""
        allfp = np.sort(np.concatenate(self._fp_conf)) if self._fp_conf else np.zeros(0)
        budget = int(np.floor(fp_target * self.frames + 1e-9))
        t = float(np.nextafter(allfp[-budget - 1], np.inf)) if allfp.size > budget else 0.0
        return self.curve([t])[0]

    def curve(self, thresholds) -> list[dict]:
        best = np.asarray(self._obj_best, np.float64)
        out = []
        for t in thresholds:
            n_fp = [int((c >= t).sum()) for c in self._fp_conf]
            out.append({
                "p_thresh": float(t),
                "detection_rate": float((best >= t).mean()) if best.size else 0.0,
                "fp_per_frame": float(np.sum(n_fp)) / self.frames if self.frames else 0.0,
                "frames_with_fp": float(np.mean([n > 0 for n in n_fp])) if self.frames else 0.0,
            })
        return out
