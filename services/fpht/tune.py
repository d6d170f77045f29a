"""Working point of FPHT from held-out rendered frames (never the test split).

    python -m services.fpht.tune --data data/tune2048 --split train --gammas 6,9,12,16,20,25 \
        [--set field=json ...] [--fp-target 0.5] [--out tune.json]

Per frame the stereo step runs once (its disparity messages are kept), then FPHT for every γ;
each result is judged by the paper's metric (services.eval). The working point is the smallest
γ whose false positives per frame stay at or below ``--fp-target``: the paper's way of fixing
FPHT's threshold by the false-positive rate. Also reports the misses: for every missed object,
the best obstacle share any stixel over it reached (a stixel too large for a small obstacle
shows as a share between 0 and 0.5).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def judge(frames, cfgs) -> list[dict]:
    """Tallies per config over ``frames`` (list of (StereoFrame, Disparity, LafFrame))."""
    from services.common.stixels import firm
    from services.eval.metric import FrameTruth, ignore_band_px
    from services.eval.runner import gt_objects
    from services.eval.tally import MethodTally
    from services.fpht.step import fpht_columns

    out = []
    for cfg in cfgs:
        tally, ms, misses, counts = MethodTally(), [], [], {}
        for stereo, disp, f in frames:
            t0 = time.perf_counter()
            cols, diag = fpht_columns(stereo, disp, cfg)
            cols = firm(cols)  # FPHT's own output (the tentative tier is the fusion's)
            ms.append((time.perf_counter() - t0) * 1e3)
            for band, d in diag.items():
                for k, v in d.as_dict().items():
                    counts[f"{band}_{k}"] = counts.get(f"{band}_{k}", 0) + v
            truth = FrameTruth(f.labels, f.instances, ignore_band_px(f.camera.fx))
            match = truth.match(cols)
            objs = gt_objects(f)
            tally.add(match, objs)
            misses += _misses(truth, cols, match, objs)
        out.append({"config": cfg.model_dump(), "fpht_median_ms": float(np.median(ms)),
                    "counts_per_frame": {k: v / len(frames) for k, v in counts.items()},
                    **tally.summary(), "misses": misses})
    return out


def _misses(truth, cols, match, objs) -> list[dict]:
    """Missed objects: height, distance and the best obstacle share of a stixel over them."""
    from services.eval.metric import stixel_rects

    u0, u1, v0, v1 = stixel_rects(cols, truth.shape)
    rows = []
    for o in objs:
        if o.instance_id in match.detected:
            continue
        mask = truth.instances == o.instance_id
        over = [i for i in range(len(u0)) if mask[v0[i]:v1[i], u0[i]:u1[i]].any()]
        best = max((float(match.obstacle_fraction[i]) for i in over), default=None)
        rows.append({"height_px": round(o.height_px, 1), "distance_m": round(o.distance_m, 1),
                     "stixels_over": len(over), "best_share": best})
    return rows


def stereo_frames(data: str, split: str, limit: int, stereo_cfg, progress: bool = False):
    """(StereoFrame, Disparity, LafFrame) of the first ``limit`` frames of a folder: the camera
    message as the camera publishes it and the stereo step's disparity, once per frame."""
    from tqdm import tqdm

    from services.camera.laf import LafDataset
    from services.camera.sources import stereo_message
    from services.stereo.step import StereoStep

    step = StereoStep(stereo_cfg)
    ds = LafDataset(data, split)
    refs = ds.frames()[:limit]
    for i, ref in enumerate(tqdm(refs, desc=split, unit="frame", file=sys.stderr, disable=not progress)):
        f = ds.load(ref)
        sf = stereo_message(f, i, 0)
        yield sf, step(sf), f


def main(argv=None) -> int:
    from services.fpht.config import FphtConfig
    from services.stereo.config import StereoConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="train")
    ap.add_argument("--limit", type=int, default=1000)
    ap.add_argument("--gammas", default="9")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=JSON", help="FphtConfig override")
    ap.add_argument("--stereo", action="append", default=[], metavar="FIELD=JSON", help="StereoConfig override")
    ap.add_argument("--fp-target", type=float, default=0.5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.split == "test":
        print("refusing to tune on the test split", file=sys.stderr)
        return 2
    over = {k: json.loads(v) for k, _, v in (s.partition("=") for s in args.set)}
    sover = {k: json.loads(v) for k, _, v in (s.partition("=") for s in args.stereo)}
    frames = list(stereo_frames(args.data, args.split, args.limit, StereoConfig(**sover)))
    gammas = [float(g) for g in args.gammas.split(",")]
    results = judge(frames, [FphtConfig(**{**over, "gamma": g}) for g in gammas])
    rows = [{"gamma": g, "detection_rate": r["detection_rate"], "fp_per_frame": r["fp_per_frame"],
             "by_height_px": r["by_height_px"], "by_distance": r["by_distance"],
             "fpht_median_ms": r["fpht_median_ms"], "counts_per_frame": r["counts_per_frame"],
             "misses": r["misses"]} for g, r in zip(gammas, results)]
    ok = [r["gamma"] for r in rows if r["fp_per_frame"] <= args.fp_target]
    doc = {"data": args.data, "split": args.split, "frames": len(frames), "fp_target": args.fp_target,
           "working_gamma": min(ok) if ok else None, "overrides": over, "rows": rows}
    for r in rows:
        print(f"gamma {r['gamma']:6.1f}: detection {100 * r['detection_rate']:5.1f} %  "
              f"FP/frame {r['fp_per_frame']:.2f}  {r['fpht_median_ms']:.0f} ms", file=sys.stderr)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(doc, fh, indent=1)
    print(json.dumps({k: doc[k] for k in ("frames", "fp_target", "working_gamma")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
