"""Fusion-Prob's threshold from held-out reports in groups: the largest detection whose false
positives per frame stay at or below the target in *every* group.

    python -m services.fusion.working_point \
        --group trainpal=R/tune2048,R/tune2048b --group testpal=R/valA2048,R/valA2048b,R/valA2048c \
        --group B=R/valB2048,R/valB2048b,R/valB2048c [--fp-max 0.5] [--out pick.json]

Each R/… is a ``lostcargo eval`` report folder of held-out frames (never the test split) made with
the settings under study; its ``threshold_sweep`` holds Fusion-Prob's detection and false positives
at every threshold. Pooling every held-out frame lets a lenient group hide a strict one: frames
rendered in the training palette made half the false positives of frames in the test split's
palette at the same threshold (README, tuning table), so the target holds per group here.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from services.eval.paired import load_report


def _counts(report: dict, i: int) -> tuple[int, int, int, int]:
    """(detected, objects, false positives, frames) of a report at the sweep's i-th threshold."""
    point = report["threshold_sweep"]["curve"][i]
    return (round(point["detection_rate"] * report["objects"]), report["objects"],
            round(point["fp_per_frame"] * report["frames"]), report["frames"])


def sweep_by_group(groups: dict[str, list[dict]]) -> list[dict]:
    """Per threshold of the reports' common sweep: each group's detected / objects and FP per frame.

    ValueError when a report has no sweep or the reports' thresholds differ."""
    reports = [r for rs in groups.values() for r in rs]
    if not reports:
        raise ValueError("no reports given")
    sweeps = [r.get("threshold_sweep", {}).get("curve") for r in reports]
    if any(not s for s in sweeps):
        raise ValueError("a report has no Fusion-Prob threshold sweep (evaluate with the fusion-prob method)")
    thresholds = [p["p_thresh"] for p in sweeps[0]]
    if any([p["p_thresh"] for p in s] != thresholds for s in sweeps):
        raise ValueError("the reports were swept over different thresholds")
    rows = []
    for i, t in enumerate(thresholds):
        row = {"p_thresh": t, "groups": {}}
        for name, rs in groups.items():
            det, obj, fp, frames = (sum(c) for c in zip(*(_counts(r, i) for r in rs)))
            row["groups"][name] = {"detected": det, "objects": obj, "false_positives": fp, "frames": frames,
                                   "fp_per_frame": fp / frames if frames else 0.0}
        row["detected"] = sum(g["detected"] for g in row["groups"].values())
        rows.append(row)
    return rows


def pick(rows: list[dict], fp_max: float) -> dict | None:
    """The row with the most detections whose every group stays at or below ``fp_max`` FP per frame;
    among ties the one with the fewest false positives, then the lowest threshold. None when no
    threshold qualifies.

    Example: two groups; the lenient one alone would allow 0.1, the strict one needs 0.5.
        >>> g = lambda d, fp: {"detected": d, "false_positives": fp, "fp_per_frame": fp / 10}
        >>> rows = [{"p_thresh": 0.1, "detected": 9, "groups": {"a": g(5, 2), "b": g(4, 8)}},
        ...         {"p_thresh": 0.5, "detected": 7, "groups": {"a": g(4, 1), "b": g(3, 4)}}]
        >>> pick(rows, 0.5)["p_thresh"]
        0.5
    """
    ok = [r for r in rows if all(g["fp_per_frame"] <= fp_max for g in r["groups"].values())]
    def false_positives(r):
        return sum(g["false_positives"] for g in r["groups"].values())

    return max(ok, key=lambda r: (r["detected"], -false_positives(r), -r["p_thresh"])) if ok else None


def _group(text: str) -> tuple[str, list[str]]:
    name, sep, paths = text.partition("=")
    if not sep or not name or not paths:
        raise argparse.ArgumentTypeError(f"--group expects NAME=REPORT[,REPORT...], got {text!r}")
    return name, [p for p in paths.split(",") if p]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--group", type=_group, action="append", required=True, metavar="NAME=REPORT[,REPORT...]",
                    help="a group of held-out report folders (repeatable)")
    ap.add_argument("--fp-max", type=float, default=0.5, help="false positives per frame allowed in each group")
    ap.add_argument("--out", type=Path, default=None, help="write every threshold's figures and the pick as JSON")
    args = ap.parse_args(argv)
    try:
        groups = {name: [load_report(p, per_instance=False) for p in paths] for name, paths in args.group}
        rows = sweep_by_group(groups)
    except ValueError as exc:
        print(f"working_point: {exc}", file=sys.stderr)
        return 2
    best = pick(rows, args.fp_max)
    for r in rows:
        cells = "  ".join(f"{n} {g['detected']}/{g['objects']} at {g['fp_per_frame']:.2f}" for n, g in r["groups"].items())
        mark = "  <- pick" if r is best else ""
        print(f"p_thresh {r['p_thresh']:.2f}: {r['detected']:4d} detected  {cells}{mark}")
    if best is None:
        print(f"no threshold keeps every group at or below {args.fp_max} FP per frame")
    if args.out:
        args.out.write_text(json.dumps({"fp_max": args.fp_max, "pick": best, "thresholds": rows}, indent=2) + "\n")
    return 0 if best is not None else 1


if __name__ == "__main__":
    sys.exit(main())
