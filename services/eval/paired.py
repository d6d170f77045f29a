"""Two reports on the same scenes, compared instance by instance.

The style-A and style-B test splits are rendered from one seed: the same layouts and obstacles in
two looks. The difference of a method's detection rate between them is then a paired difference,
and its interval is much narrower than the two rates' intervals side by side suggest: a frame whose
obstacles are hard in one look tends to be hard in the other. The interval resamples whole frames
(both reports' outcomes of a frame travel together) with ``tally.frame_resamples``, as the
interval of one report's rate does.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from services.eval.tally import frame_resamples


def load_report(path: str | Path, per_instance: bool = True) -> dict:
    """A report's metrics.json (the folder or the file); ValueError naming the path and the problem.
    ``per_instance``: the report must hold every instance's outcome (what pairing needs)."""
    p = Path(path)
    if p.is_dir():
        p = p / "metrics.json"
    try:
        metrics = json.loads(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"{p}: no such report (run lostcargo eval --out {p.parent} first)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not a JSON report ({exc})") from None
    methods = metrics.get("methods") if isinstance(metrics, dict) else None
    if not methods:
        raise ValueError(f"{p}: not a lostcargo eval report (no methods)")
    if per_instance and not all("instance_hits" in m for m in methods.values()):
        raise ValueError(f"{p}: the report has no per-instance outcomes (made by an older lostcargo eval); "
                         "run the evaluation there again")
    return metrics


def _names(metrics: dict) -> list[str] | None:
    """The report's frame names, where it has a distinct one for every frame."""
    names = metrics.get("frame_names") or []
    ok = len(names) == metrics.get("frames") and all(names) and len(set(names)) == len(names)
    return names if ok else None


def pairing(here: dict, there: dict) -> str:
    """How frames pair: by name where the reports share frame names, else by position (the two
    styles' renders of one seed are named apart, synth_… and synthB_…, but come in the same order)."""
    a, b = _names(here), _names(there)
    return "name" if a and b and set(a) & set(b) else "position"


def _outcomes(metrics: dict, method: str, by: str) -> dict[tuple[str, int], bool]:
    """(frame key, instance id) → found."""
    names = _names(metrics) if by == "name" else None
    key = (lambda f: names[f]) if names else str
    return {(key(f), int(i)): bool(h) for f, i, h in metrics["methods"][method]["instance_hits"]}


def paired_gap(here: dict, there: dict, method: str, resamples: int = 2000, seed: int = 0) -> dict | None:
    """``method``'s detection rate in ``here`` minus that in ``there`` on the instances both hold,
    with a 95 % interval (frames resampled); None when they share no instance.

    Example: two frames, one object each; here finds both, there the first only.
        >>> a = {"frames": 2, "frame_names": ["f0", "f1"], "methods": {"m": {"instance_hits": [[0, 1, 1], [1, 1, 1]]}}}
        >>> b = {"frames": 2, "frame_names": ["f0", "f1"], "methods": {"m": {"instance_hits": [[0, 1, 1], [1, 1, 0]]}}}
        >>> g = paired_gap(a, b, "m")
        >>> g["gap"], g["found_here_only"], g["found_there_only"], g["gap_ci95"]
        (0.5, 1, 0, [0.0, 1.0])
    """
    by = pairing(here, there)
    a, b = _outcomes(here, method, by), _outcomes(there, method, by)
    common = sorted(set(a) & set(b))
    if not common:
        return None
    frames = {f: i for i, f in enumerate(sorted({f for f, _ in common}))}
    frame = np.array([frames[f] for f, _ in common], np.int64)
    hit_a = np.array([a[k] for k in common], bool)
    hit_b = np.array([b[k] for k in common], bool)
    n, (found_a, found_b) = frame_resamples(frame, len(frames), hit_a, hit_b, resamples=resamples, seed=seed)
    lo, hi = np.nanpercentile(np.where(n > 0, (found_a - found_b) / np.maximum(n, 1), np.nan), [2.5, 97.5])
    return {
        "paired_by": by,
        "instances": len(common),
        "instances_here_only": len(a) - len(common),
        "instances_there_only": len(b) - len(common),
        "detection_rate": float(hit_a.mean()),
        "detection_rate_there": float(hit_b.mean()),
        "gap": float(hit_a.mean() - hit_b.mean()),
        "gap_ci95": [float(lo), float(hi)],
        "found_here_only": int((hit_a & ~hit_b).sum()),
        "found_there_only": int((hit_b & ~hit_a).sum()),
    }


def paired_report(here: dict, there: dict, there_name: str) -> dict:
    """:func:`paired_gap` for every method both reports hold."""
    methods = {m: g for m in here["methods"] if m in there["methods"]
               if (g := paired_gap(here, there, m)) is not None}
    return {"report": there_name, "paired_by": pairing(here, there), "methods": methods}


__all__ = ["load_report", "paired_gap", "paired_report", "pairing"]
