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

``--weights U,F,D`` (repeatable) chooses the cue weights of eqs. 1-2 as well: each report's
candidates (candidates.npz, services/eval/candidates.py) are combined again with every triple
given, and the triple and threshold with the most detections under the rule win. ``--check
NAME=REPORT,...`` adds groups that are scored at the pick but take no part in choosing it (e.g.
one look left out, to see whether a choice made on the others carries over).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from services.common.groups import parse_group
from services.eval.paired import load_report
from services.fusion.config import FusionConfig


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


def pick(rows: list[dict], fp_max: float, ceiling: float = 1.0) -> dict | None:
    """The row with the most detections whose every group stays at or below ``fp_max`` FP per frame
    and whose threshold is at most ``ceiling``; among ties the one with the fewest false
    positives, then the lowest threshold. None when no threshold qualifies.

    Example: two groups; the lenient one alone would allow 0.1, the strict one needs 0.5.
        >>> g = lambda d, fp: {"detected": d, "false_positives": fp, "fp_per_frame": fp / 10}
        >>> rows = [{"p_thresh": 0.1, "detected": 9, "groups": {"a": g(5, 2), "b": g(4, 8)}},
        ...         {"p_thresh": 0.5, "detected": 7, "groups": {"a": g(4, 1), "b": g(3, 4)}}]
        >>> pick(rows, 0.5)["p_thresh"]
        0.5
    """
    ok = [r for r in rows if r["p_thresh"] <= ceiling + 1e-9
          and all(g["fp_per_frame"] <= fp_max for g in r["groups"].values())]
    return max(ok, key=lambda r: (r["detected"], -_false_positives(r), -r["p_thresh"])) if ok else None


def _group(text: str) -> tuple[str, list[str]]:
    try:
        return parse_group(text, "REPORT")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--group {exc}") from None


def _weights(text: str) -> tuple[float, float, float]:
    try:
        w = tuple(float(x) for x in text.split(","))
    except ValueError:
        w = ()
    if len(w) != 3 or any(x < 0 for x in w):
        raise argparse.ArgumentTypeError(f"--weights expects three weights >= 0 (UON,FPHT,disparity), got {text!r}")
    return w


def load_candidates(paths: dict[str, list[str]]) -> dict[str, list[dict]]:
    """Every group's reports' candidates (services/eval/candidates.py), read once."""
    from services.eval.candidates import load

    return {name: [load(p) for p in ps] for name, ps in paths.items()}


def rescored_report(log: dict, cfg: FusionConfig) -> dict:
    """The figures of a report's candidates combined as ``cfg`` says, in the shape
    :func:`sweep_by_group` reads (objects, frames, threshold_sweep)."""
    from services.eval.candidates import rescored_sweep
    from services.eval.runner import SWEEP_THRESHOLDS

    return {"objects": len(log["object_instance"]), "frames": int(log["frames"]),
            "threshold_sweep": {"curve": rescored_sweep(log, cfg).curve(SWEEP_THRESHOLDS)}}


def _false_positives(row: dict) -> int:
    return sum(g["false_positives"] for g in row["groups"].values())


def _line(r: dict) -> str:
    return "  ".join(f"{n} {g['detected']}/{g['objects']} at {g['fp_per_frame']:.2f}" for n, g in r["groups"].items())


def uon_alone(cfg: FusionConfig, p_uon: float) -> float:
    """The fused confidence of a UON stixel of mean p(obstacle) ``p_uon`` when FPHT's stixels did not
    arrive and the disparity is neutral (both cues 0.5): what the fusion can still report with the
    geometric channel down. The picks keep their threshold at or below it."""
    from services.fusion.core import combine, cue_weights

    return float(combine([np.array([p_uon]), np.array([0.5]), np.array([0.5])], cfg.p_prior, cfg.p_clip,
                         cue_weights(cfg))[0])


def choose_weights(logs: dict[str, list[dict]], triples: list[tuple[float, float, float]], fp_max: float,
                   uon_alone_p: float = 0.95, base: FusionConfig = FusionConfig()) -> list[dict]:
    """Per weight triple: its threshold rows over the groups and its pick (None: no threshold
    qualifies, or none that a UON stixel of ``uon_alone_p`` reaches alone), best first (most
    detections, then fewest false positives, then nearest the paper's weights)."""
    out = []
    for w in triples:
        cfg = base.model_copy(update={"weight_uon": w[0], "weight_fpht": w[1], "weight_disp": w[2]})
        rows = sweep_by_group({n: [rescored_report(log, cfg) for log in ls] for n, ls in logs.items()})
        ceiling = uon_alone(cfg, uon_alone_p) if uon_alone_p else 1.0
        out.append({"weights": list(w), "rows": rows, "pick": pick(rows, fp_max, ceiling)})
    # ties go to the triple nearest the paper's (1, 1, 1)
    return sorted(out, key=lambda c: (c["pick"] is None,
                                      (-c["pick"]["detected"], _false_positives(c["pick"])) if c["pick"] else (0, 0),
                                      sum(abs(x - 1.0) for x in c["weights"])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--group", type=_group, action="append", required=True, metavar="NAME=REPORT[,REPORT...]",
                    help="a group of held-out report folders (repeatable)")
    ap.add_argument("--check", type=_group, action="append", default=[], metavar="NAME=REPORT[,REPORT...]",
                    help="a group scored at the pick that takes no part in choosing it (repeatable)")
    ap.add_argument("--weights", type=_weights, action="append", default=[], metavar="U,F,D",
                    help="cue weights of UON, FPHT and disparity to choose among (repeatable; needs the reports' "
                         "candidates.npz)")
    ap.add_argument("--fp-max", type=float, default=0.5, help="false positives per frame allowed in each group")
    ap.add_argument("--uon-alone", type=float, default=0.95, metavar="P",
                    help="the pick must still report a UON stixel of mean p(obstacle) P when FPHT's stixels are "
                         "missing and the disparity is neutral (the geometric channel down; 0 = no such demand)")
    ap.add_argument("--out", type=Path, default=None, help="write every threshold's figures and the pick as JSON")
    args = ap.parse_args(argv)
    paths = dict(args.group)
    checks = dict(args.check)
    doc: dict = {"fp_max": args.fp_max}
    try:
        if args.weights:
            ranked = choose_weights(load_candidates(paths), args.weights, args.fp_max, args.uon_alone)
            for c in ranked:
                p = c["pick"]
                text = f"p_thresh {p['p_thresh']:.2f}: {p['detected']:4d} detected, {_false_positives(p)} FP  {_line(p)}" \
                    if p else "no threshold qualifies"
                print(f"weights {','.join(f'{x:g}' for x in c['weights']):12s} {text}")
            best_w = ranked[0]["weights"]
            rows, best = ranked[0]["rows"], ranked[0]["pick"]
            doc["weights"] = best_w
            doc["ranked"] = [{"weights": c["weights"], "pick": c["pick"]} for c in ranked]
            cfg = FusionConfig(weight_uon=best_w[0], weight_fpht=best_w[1], weight_disp=best_w[2])
            checked = {n: [rescored_report(log, cfg) for log in ls] for n, ls in load_candidates(checks).items()}
            print(f"chosen weights {','.join(f'{x:g}' for x in best_w)}:")
        else:
            groups = {name: [load_report(p, per_instance=False) for p in ps] for name, ps in paths.items()}
            rows = sweep_by_group(groups)
            # the reports were fused with the shipped weights (FusionConfig's defaults)
            best = pick(rows, args.fp_max, uon_alone(FusionConfig(), args.uon_alone) if args.uon_alone else 1.0)
            checked = {n: [load_report(p, per_instance=False) for p in ps] for n, ps in checks.items()}
        check_rows = sweep_by_group(checked) if checked else None
    except ValueError as exc:
        print(f"working_point: {exc}", file=sys.stderr)
        return 2
    for r in rows:
        mark = "  <- pick" if r is best else ""
        print(f"p_thresh {r['p_thresh']:.2f}: {r['detected']:4d} detected  {_line(r)}{mark}")
    if best is None:
        print(f"no threshold keeps every group at or below {args.fp_max} FP per frame")
    elif check_rows is not None:
        at = next(r for r in check_rows if r["p_thresh"] == best["p_thresh"])
        doc["check"] = at
        print(f"checked at p_thresh {best['p_thresh']:.2f}: {at['detected']} detected, {_false_positives(at)} FP  "
              f"{_line(at)}")
    if args.out:
        args.out.write_text(json.dumps({**doc, "pick": best, "thresholds": rows}, indent=2) + "\n")
    return 0 if best is not None else 1


if __name__ == "__main__":
    sys.exit(main())
