"""Every Fusion-Prob candidate of a report with its three cues and its match (``candidates.npz``).

A report's threshold sweep answers "which threshold" for the fusion it was run with; the cues
themselves (p_UON, p_FPHT, p_D) do not depend on how they are combined, so with them on disk the
combination (the cue weights of eqs. 1-2, the prior) can be chosen on held-out reports without
running the detectors again (``python -m services.fusion.working_point --weights …``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from services.eval.metric import FrameMatch
from services.eval.tally import GtObject, ThresholdSweep
from services.fusion.config import FusionConfig

FILE = "candidates.npz"
CUES = ("p_uon", "p_fpht", "p_disp")


class CandidateLog:
    """The candidates' cues and matches, frame by frame, and every frame's ground-truth instances."""

    def __init__(self) -> None:
        self._cands: list[dict[str, np.ndarray]] = []
        self._objects: list[tuple[int, int]] = []  # (frame, instance id)
        self.frames = 0

    def add(self, frame: int, cands: dict, match: FrameMatch, objects: list[GtObject]) -> None:
        n = len(match.tp)
        self._cands.append({"frame": np.full(n, frame, np.int32), "tp": match.tp, "fp": match.fp,
                            "instance": match.instance.astype(np.int64),
                            **{k: np.asarray(cands[k], np.float32) for k in CUES}})
        self._objects += [(frame, o.instance_id) for o in objects]
        self.frames = max(self.frames, frame + 1)

    def arrays(self) -> dict[str, np.ndarray]:
        keys = ("frame", "tp", "fp", "instance") + CUES
        empty = {"frame": np.int32, "tp": bool, "fp": bool, "instance": np.int64}
        out = {k: (np.concatenate([c[k] for c in self._cands]) if self._cands else np.zeros(0, empty.get(k, np.float32)))
               for k in keys}
        objs = np.asarray(self._objects, np.int64).reshape(-1, 2)
        out.update(object_frame=objs[:, 0], object_instance=objs[:, 1], frames=np.int64(self.frames))
        return out

    def save(self, path: Path) -> Path:
        np.savez_compressed(path, **self.arrays())
        return path


def load(path) -> dict[str, np.ndarray]:
    """A report folder's (or file's) candidates; ValueError naming the file when it is missing or
    lacks a field (reports written before the candidates were kept have none)."""
    p = Path(path)
    if p.is_dir():
        p = p / FILE
    if not p.is_file():
        raise ValueError(f"{p} not found (evaluate again with lostcargo eval: older reports keep no candidates)")
    try:
        with np.load(p) as z:
            log = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{p} cannot be read: {exc}") from None
    missing = [k for k in ("frame", "tp", "fp", "instance", "object_frame", "object_instance", "frames") + CUES
               if k not in log]
    if missing:
        raise ValueError(f"{p} lacks {', '.join(missing)}")
    return log


def rescored_sweep(log: dict[str, np.ndarray], cfg: FusionConfig) -> ThresholdSweep:
    """The threshold sweep the log's candidates give when combined as ``cfg`` says (prior, clip,
    cue weights); the cues themselves are the ones recorded.

    Example: one frame, one candidate on instance 7 with cues 0.8, 0.5, 0.5: at the paper's
    weights it scores 0.8, with UON's weight 0 it scores 0.5:
        >>> from services.eval.metric import FrameMatch
        >>> log = CandidateLog()
        >>> m = FrameMatch(np.array([True]), np.array([False]), np.array([7]), np.zeros(1), np.ones(1), {7})
        >>> log.add(0, {"p_uon": [0.8], "p_fpht": [0.5], "p_disp": [0.5]}, m, [GtObject(7, 10.0, 0.2, 12.0)])
        >>> a = log.arrays()
        >>> [r["detection_rate"] for r in rescored_sweep(a, FusionConfig()).curve([0.7])]
        [1.0]
        >>> [r["detection_rate"] for r in rescored_sweep(a, FusionConfig(weight_uon=0.0)).curve([0.7])]
        [0.0]
    """
    from services.fusion.core import combine, cue_weights

    conf = combine([log[k].astype(np.float64) for k in CUES], cfg.p_prior, cfg.p_clip, cue_weights(cfg)) \
        if len(log["frame"]) else np.zeros(0)
    sweep = ThresholdSweep()
    for f in range(int(log["frames"])):
        sel = log["frame"] == f
        match = FrameMatch(tp=log["tp"][sel], fp=log["fp"][sel], instance=log["instance"][sel],
                           free_fraction=np.zeros(int(sel.sum())), obstacle_fraction=np.zeros(int(sel.sum())))
        objects = [GtObject(int(i), float("nan"), float("nan"), float("nan"))
                   for i in log["object_instance"][log["object_frame"] == f]]
        sweep.add(match, conf[sel], objects)
    return sweep
