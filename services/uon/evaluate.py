"""Quick evaluation of a UON model on a Lost and Found style split (model card figures).

Runs the deployed path (onnxruntime, :func:`services.uon.pipeline.run_uon` with the frame's
disparity) and reports pixel metrics (per-class IoU, obstacle-vs-free-space AP) and object-level
counts of the UON stixels (:func:`services.uon.metrics.object_counts`: detection rate, false
positives per frame, frames with a false positive). The evaluation of record is ``lostcargo eval``;
this one exists so training can be judged without the rest of the pipeline.

    python -m services.uon.evaluate --data data/synth --split test [--model models/uon.onnx]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def evaluate(model_path: str, data: str, split: str = "test", limit: int | None = None,
             input_width: int = 1024, stixel_width: int = 8, threads: int = 2, progress: bool = True,
             held_out_every: int | None = None, **stixel_options) -> dict:
    """Figures of ``model_path`` on ``split`` of ``data``.

    ``held_out_every=N`` keeps only every N-th frame (index % N == N - 1): with ``split="train"``
    and the training's ``--val-every`` these are exactly the frames training held out, so stixel
    settings can be tuned without touching the test split.
    """
    from tqdm import tqdm

    from services.camera.laf import LafDataset
    from services.uon.config import UonConfig, resolve_model_path
    from services.uon.inference import load_checked, probs_at
    from services.uon.labels import classes_from_labels
    from services.uon.metrics import PixelMetrics, object_counts
    from services.uon.pipeline import run_uon

    cfg = UonConfig(model_path=model_path, input_width=input_width, stixel_width=stixel_width,
                    intra_op_threads=threads, **stixel_options)
    model = load_checked(resolve_model_path(model_path), cfg.providers, (threads, 1), input_width)
    ds = LafDataset(data, split)
    refs = ds.frames()
    if held_out_every:
        refs = [r for i, r in enumerate(refs) if i % held_out_every == held_out_every - 1]
    refs = refs[:limit] if limit else refs
    pix = PixelMetrics()
    tot = {"instances": 0, "detected": 0, "stixels": 0, "false_positives": 0}
    frames_with_fp = 0
    infer_ms = []
    for ref in tqdm(refs, desc=f"evaluate {split}", unit="frame", disable=not progress):
        f = ds.load(ref)
        res = run_uon(model, f.left, f.camera, cfg, f.disparity)
        infer_ms.append(res.infer_ms)
        classes = classes_from_labels(f.labels)
        pix.add(probs_at(res.probs, classes.shape), classes)
        inst = f.instances if f.instances is not None else np.zeros(classes.shape, np.int32)
        band = max(1, round(10 * classes.shape[1] / 2048))
        c = object_counts(res.columns, classes, inst, band)
        frames_with_fp += c["false_positives"] > 0
        for k, v in c.items():
            tot[k] += v
    out = {"model": str(model.path), "data": str(data), "split": split, "frames": len(refs), **pix.summary()}
    out["instances"] = tot["instances"]
    out["detection_rate"] = tot["detected"] / tot["instances"] if tot["instances"] else float("nan")
    out["fp_per_frame"] = tot["false_positives"] / max(1, len(refs))
    out["frames_with_fp_pct"] = 100.0 * frames_with_fp / max(1, len(refs))
    out["stixels_per_frame"] = tot["stixels"] / max(1, len(refs))
    out["inference_median_ms"] = float(np.median(infer_ms)) if infer_ms else float("nan")
    return out


def sweep(model_path: str, data: str, split: str = "train", held_out_every: int | None = 10,
          input_width: int = 1024, threads: int = 2, min_confidence=(0.0, 0.5, 0.6, 0.7, 0.8, 0.9),
          min_rows=(1, 2, 3), obstacle_fraction=(0.5, 0.25), stixel_width=(8,),
          progress: bool = True) -> list[dict]:
    """Object-level figures for a grid of stixel settings; the network runs once per frame.

    Meant for the held-out frames of the train split (never tune on the test split).
    """
    import itertools

    from tqdm import tqdm

    from services.camera.laf import LafDataset
    from services.uon.config import UonConfig, resolve_model_path
    from services.uon.inference import load_checked
    from services.uon.labels import classes_from_labels
    from services.uon.metrics import object_counts
    from services.uon.pipeline import stixels_from_probs

    model = load_checked(resolve_model_path(model_path), None, (threads, 1), input_width)
    ds = LafDataset(data, split)
    refs = ds.frames()
    if held_out_every:
        refs = [r for i, r in enumerate(refs) if i % held_out_every == held_out_every - 1]
    cached = []
    for ref in tqdm(refs, desc="infer", unit="frame", disable=not progress):
        f = ds.load(ref)
        inst = f.instances if f.instances is not None else np.zeros(f.labels.shape, np.int32)
        cached.append((model.predict(f.left, input_width), f.camera, f.disparity, classes_from_labels(f.labels), inst))
    rows = []
    for sw, mc, mr, of in itertools.product(stixel_width, min_confidence, min_rows, obstacle_fraction):
        cfg = UonConfig(input_width=input_width, stixel_width=sw, min_confidence=mc, min_rows=mr,
                        obstacle_fraction=of)
        tot = {"instances": 0, "detected": 0, "stixels": 0, "false_positives": 0}
        with_fp = 0
        for probs, cam, disp, classes, inst in cached:
            cols, _ = stixels_from_probs(probs, cam, cfg, disp)
            c = object_counts(cols, classes, inst, max(1, round(10 * classes.shape[1] / 2048)))
            with_fp += c["false_positives"] > 0
            for k, v in c.items():
                tot[k] += v
        rows.append({"stixel_width": sw, "min_confidence": mc, "min_rows": mr, "obstacle_fraction": of,
                     "detection_rate": tot["detected"] / max(1, tot["instances"]),
                     "fp_per_frame": tot["false_positives"] / max(1, len(cached)),
                     "frames_with_fp_pct": 100.0 * with_fp / max(1, len(cached)), "instances": tot["instances"]})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="models/uon.onnx")
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--input-width", type=int, default=1024)
    p.add_argument("--stixel-width", type=int, default=8)
    p.add_argument("--obstacle-fraction", type=float, default=0.5)
    p.add_argument("--min-rows", type=int, default=1)
    p.add_argument("--min-confidence", type=float, default=0.0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--held-out-every", type=int, default=None,
                   help="only every N-th frame (the frames `lostcargo train --val-every N` held out)")
    p.add_argument("--sweep", action="store_true", help="grid of stixel settings (use with --split train "
                                                        "--held-out-every N, never on test)")
    p.add_argument("--sweep-widths", default="8", help="stixel widths of the sweep, comma separated")
    a = p.parse_args(argv)
    t0 = time.time()
    if a.sweep:
        grid = dict(stixel_width=tuple(int(x) for x in a.sweep_widths.split(",")))
        for row in sweep(a.model, a.data, a.split, a.held_out_every, a.input_width, a.threads, **grid):
            print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}))
        return 0
    res = evaluate(a.model, a.data, a.split, a.limit, a.input_width, a.stixel_width, a.threads,
                   held_out_every=a.held_out_every, obstacle_fraction=a.obstacle_fraction, min_rows=a.min_rows,
                   min_confidence=a.min_confidence)
    res["wall_s"] = round(time.time() - t0, 1)
    json.dump(res, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
