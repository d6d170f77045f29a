"""Object-level figures of FPHT alone on a rendered Lost and Found style folder (a tool, not a test).

    python -m tests.fpht.eval_fpht --data data/synth --split test --limit 100 [--set gamma=12 ...]

Per frame: SGM at the stereo defaults (cached under --cache so that config sweeps skip it), then
FPHT at its defaults plus the --set overrides, judged by the paper's metric (services.eval.metric)
in the label image's pixels. Prints detection rate overall and for obstacles at least 10 / 20 px
tall, false positives per frame and the share of frames with a false positive.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np


def main(argv=None) -> int:
    from tqdm import tqdm

    from services.camera.laf import LafDataset
    from services.common.stixels import scale_columns
    from services.eval.metric import ignore_band_px, match_frame
    from services.fpht.config import FphtConfig
    from services.fpht.detector import detect
    from services.stereo.config import StereoConfig
    from services.stereo.sgm import compute_disparity

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, default=100)
    ap.add_argument("--cache", default="/tmp/lostcargo-fpht-eval-cache")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=JSON")
    ap.add_argument("--sweep", default=None, metavar="FIELD=V1,V2,...", help="evaluate several values of one field")
    args = ap.parse_args(argv)

    over = {}
    for item in args.set:
        k, _, v = item.partition("=")
        over[k] = json.loads(v)
    variants = [over]
    if args.sweep:
        k, _, vals = args.sweep.partition("=")
        variants = [{**over, k: json.loads(v)} for v in vals.split(",")]
    cfgs = [FphtConfig(**v) for v in variants]

    ds = LafDataset(args.data, args.split)
    refs = list(ds.frames())[: args.limit]
    cache = pathlib.Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    stereo = StereoConfig()
    tallies = [dict(fp=0, frames_fp=0, det=0, n=0, det10=0, n10=0, det20=0, n20=0) for _ in cfgs]
    for ref in tqdm(refs, desc="fpht eval", unit="frame", file=sys.stderr):
        f = ds.load(ref)
        path = cache / f"{ref.stem}_{stereo.processing_width}.npy"
        if path.exists():
            disp = np.load(path)
            cam = f.camera.scaled(stereo.processing_width)
        else:
            disp, cam = compute_disparity(f.left, f.right, f.camera, stereo)
            np.save(path, disp)
        objs = f.instances_gt()
        band = ignore_band_px(f.camera.fx)
        for cfg, t in zip(cfgs, tallies):
            cols = scale_columns(detect(f.left, f.right, disp, cam, cfg), f.camera.width / cam.width)
            m = match_frame(cols, f.labels, f.instances, band)
            t["fp"] += m.n_fp
            t["frames_fp"] += m.n_fp > 0
            for o in objs:
                hit = o.instance_id in m.detected
                t["n"] += 1
                t["det"] += hit
                if o.height_px >= 10:
                    t["n10"] += 1
                    t["det10"] += hit
                if o.height_px > 20:
                    t["n20"] += 1
                    t["det20"] += hit
    for v, t in zip(variants, tallies):
        rate = lambda a, b: f"{100 * a / b:.1f} % ({a}/{b})" if b else "n/a"
        print(f"{v}: detection {rate(t['det'], t['n'])}, >=10 px {rate(t['det10'], t['n10'])}, "
              f">20 px {rate(t['det20'], t['n20'])}; FP/frame {t['fp'] / max(len(refs), 1):.3f}, "
              f"frames with FP {100 * t['frames_fp'] / max(len(refs), 1):.1f} %  [{len(refs)} frames]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
