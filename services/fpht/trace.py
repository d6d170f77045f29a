"""Where FPHT loses each instance it misses, on held-out rendered frames (never the test split).

    python -m services.fpht.trace --data data/tune2048 --split train [--set field=json ...] [--out trace.json]

Per frame the stereo step and FPHT run once with a trace of every grid
(services.fpht.detector.GridTrace); FPHT's stixels are judged by the paper's metric
(services.eval.metric) and every instance they miss gets the first stage that loses it, in the
grid of the band that owns its foot row:

* ``off the grid``: no patch centre on the instance (a quarter patch around its box);
* ``untested``: patches on it, none tested (tall surface, hidden road, no SGM match, no texture);
* ``T below gamma``: tested, none an obstacle point;
* ``points removed``: obstacle points, all removed (visibility, edge strip, reverse test);
* ``cluster rules``: points kept, no stixel of the grid on it (the T sums of clusters and stixels);
* ``dropped when the bands merge``: a stixel of the grid on it, none in the output (the merged
  tall-surface test, or the other band owning it);
* ``stixel under half on it``: an output stixel overlaps it, none a true positive.

Counts per stage, FPHT's false positives and every miss (frame, instance, distance, height, stage)
are printed as JSON.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys

import numpy as np

STAGES = ("off the grid", "untested", "T below gamma", "points removed", "cluster rules",
          "dropped when the bands merge", "stixel under half on it")


def _overlaps(cols: dict[str, np.ndarray], box: tuple[int, int, int, int], scale: float = 1.0,
              v_offset: float = 0.0) -> bool:
    """Whether any stixel of ``cols`` (processing px: input = px / scale, rows + v_offset) overlaps the
    inclusive input-pixel box (u0, v0, u1, v1)."""
    if len(cols["u"]) == 0:
        return False
    u0, v0, u1, v1 = box
    cu0 = np.asarray(cols["u"]) / scale
    cu1 = (np.asarray(cols["u"]) + np.asarray(cols["width"])) / scale
    cv0 = np.asarray(cols["v_top"]) / scale + v_offset
    cv1 = np.asarray(cols["v_bottom"]) / scale + v_offset
    return bool(np.any((cu0 <= u1) & (cu1 > u0) & (cv0 <= v1) & (cv1 >= v0)))


def loss_stage(trace, box: tuple[int, int, int, int], output: dict[str, np.ndarray]) -> str:
    """The first stage of :data:`STAGES` that loses the instance in box (u0, v0, u1, v1), inclusive
    input pixels, in the grid ``trace`` (a GridTrace of the band owning its foot row); ``output``:
    the stixels FPHT published (input pixels).

    Example: one 8 px patch at rows 8..15, columns 0..7, tested, no point on it:
        >>> from services.common.stixels import make_columns
        >>> from services.fpht.detector import GridTrace
        >>> from services.fpht.hypotheses import Grid
        >>> no = np.zeros((1, 1), bool)
        >>> t = GridTrace("grid", Grid(np.array([8]), np.array([0]), 8), ~no, no, no, make_columns(0))
        >>> loss_stage(t, (2, 10, 5, 13), make_columns(0)), loss_stage(t, (2, 30, 5, 33), make_columns(0))
        ('T below gamma', 'off the grid')
    """
    u0, v0, u1, v1 = box
    g, s = trace.grid, trace.scale
    size = g.size / s
    vc = np.asarray(g.v_s) / s + trace.v_offset + size / 2
    uc = np.asarray(g.u_s) / s + size / 2
    margin = size / 4
    rows = np.nonzero((vc >= v0 - margin) & (vc <= v1 + margin))[0]
    cols = np.nonzero((uc >= u0 - margin) & (uc <= u1 + margin))[0]
    if len(rows) == 0 or len(cols) == 0:
        return STAGES[0]
    on = np.ix_(rows, cols)
    if not trace.tested[on].any():
        return STAGES[1]
    if not trace.candidates[on].any():
        return STAGES[2]
    if not trace.points[on].any():
        return STAGES[3]
    if not _overlaps(trace.columns, box, s, trace.v_offset):
        return STAGES[4]
    if not _overlaps(output, box):
        return STAGES[5]
    return STAGES[6]


def trace_frames(frames, cfg) -> dict:
    """Counts per stage and the misses over ``frames`` (iterable of (StereoFrame, Disparity, LafFrame))."""
    from services.common.bands import band_layout
    from services.common.stixels import firm
    from services.eval.metric import FrameTruth, ignore_band_px
    from services.fpht.step import fpht_columns

    misses, found, total, fps = [], 0, 0, 0
    for stereo, disp, f in frames:
        trace: list = []
        cols, _ = fpht_columns(stereo, disp, cfg, trace)
        cols = firm(cols)  # FPHT's own output (the tentative tier is the fusion's)
        match = FrameTruth(f.labels, f.instances, ignore_band_px(f.camera.fx)).match(cols)
        fps += match.n_fp
        two_bands = len(trace) == 2
        bands = band_layout(f.camera, cfg.split_m, near_scale=disp.camera.width / f.camera.width) if two_bands else None
        for o in f.instances_gt():
            total += 1
            if o.instance_id in match.detected:
                found += 1
                continue
            box = o.bbox
            grid_trace = trace[0 if bool(bands.owner(box[3])) else 1] if two_bands else trace[0]
            misses.append({"frame": f.ref.stem, "instance_id": int(o.instance_id),
                           "distance_m": round(float(o.distance_m), 1), "height_px": int(o.height_px),
                           "band": grid_trace.where, "stage": loss_stage(grid_trace, box, cols)})
    counts = collections.Counter(m["stage"] for m in misses)
    return {"instances": total, "detected": found, "false_positives": fps, "missed": len(misses),
            "stages": {st: counts.get(st, 0) for st in STAGES}, "misses": misses}


def main(argv=None) -> int:
    from services.fpht.config import FphtConfig
    from services.fpht.tune import stereo_frames
    from services.stereo.config import StereoConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="train")
    ap.add_argument("--limit", type=int, default=1000)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=JSON", help="FphtConfig override")
    ap.add_argument("--out", default=None, help="also write the JSON to this file")
    args = ap.parse_args(argv)
    if args.split == "test":
        print("refusing to trace the test split: held-out frames only", file=sys.stderr)
        return 2
    over = {k: json.loads(v) for k, _, v in (s.partition("=") for s in args.set)}
    frames = stereo_frames(args.data, args.split, args.limit, StereoConfig(), progress=True)
    doc = {"data": args.data, "split": args.split, "overrides": over, **trace_frames(frames, FphtConfig(**over))}
    text = json.dumps(doc, indent=1)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
