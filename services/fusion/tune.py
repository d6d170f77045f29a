"""Working point of the fusion from held-out rendered frames (never the test split).

    python -m services.fusion.tune --data data/tune2048 --split train --gammas 16,40,160 \
        --uon-confidences 0.6,0.8 [--variant NAME=JSON ...] [--fp-target 0.5] [--out tune.json]

Per frame the stereo step and the UON heat map run once; FPHT runs once per γ and the UON
stixels once per ``min_confidence``. Every (γ, UON confidence, fusion variant) is then fused from
those messages exactly as the fusion node fuses them (:func:`services.fusion.frame.fuse`) and
judged by the paper's metric. A variant is a set of :class:`FusionConfig` overrides (``defaults`` =
none, ``paper`` = the paper's constants). For each combination the report gives FPHT, UON and Fusion-OR alone and the best
Fusion-Prob detection rate whose false positives per frame stay at or below ``--fp-target`` (the
threshold found exactly over the candidates' confidences), so the detector settings and the fusion
are chosen together, by the figure Table I reports.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from dataclasses import dataclass

import numpy as np


@dataclass
class HeldOutFrame:
    """One held-out frame's channel messages and its ground truth."""

    labels: np.ndarray
    instances: np.ndarray
    band_px: float  # the metric's ignore band
    objects: list
    parts: dict  # CAMERA_PART, disparity, heatmap
    fpht: dict  # gamma -> StixelFrame
    uon: dict  # min_confidence -> StixelFrame

    @property
    def truth(self):
        """The label images prepared for judging, built once (not stored in a cache file)."""
        from services.eval.metric import FrameTruth

        if "_truth" not in self.__dict__:
            self.__dict__["_truth"] = FrameTruth(self.labels, self.instances, self.band_px)
        return self.__dict__["_truth"]

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k != "_truth"}


def collect(dataset, refs, gammas, confidences, stereo_cfg, uon_cfg, fpht_cfg, progress=None) -> list[HeldOutFrame]:
    """Run the detector steps once per frame (FPHT per γ, UON stixels per confidence)."""
    from services.camera.sources import info_message, stereo_message
    from services.eval.metric import ignore_band_px
    from services.eval.runner import gt_objects
    from services.fpht.step import fpht_step
    from services.fusion.frame import CAMERA_PART
    from services.stereo.step import StereoStep
    from services.uon.step import UonStep, load_model

    stereo = StereoStep(stereo_cfg)
    model = load_model(uon_cfg)  # one network: the confidence only changes the stixels
    uon_steps = {c: UonStep(uon_cfg.model_copy(update={"min_confidence": c}), model) for c in confidences}
    first = next(iter(uon_steps.values()))
    out = []
    for i, ref in enumerate(refs):
        f = dataset.load(ref)
        frame = stereo_message(f, i, 0)  # as the camera publishes it
        disp = stereo(frame)
        heat = first.heatmap(frame)
        out.append(HeldOutFrame(
            labels=f.labels, instances=f.instances, band_px=ignore_band_px(f.camera.fx), objects=gt_objects(f),
            # the fusion hears of a camera frame as the node does: its camera.frame announcement
            parts={CAMERA_PART: info_message(f, frame.header), "disparity": disp, "heatmap": heat.message},
            fpht={g: fpht_step(frame, disp, fpht_cfg.model_copy(update={"gamma": g})) for g in gammas},
            uon={c: step.stixels(heat, disp) for c, step in uon_steps.items()}))
        if progress:
            progress(i + 1)
    return out


def judge(frames: list[HeldOutFrame], gammas, confidences, variants: dict, fp_target: float) -> list[dict]:
    from services.common.stixels import firm, select
    from services.eval.tally import MethodTally, ThresholdSweep
    from services.fusion.config import FusionConfig
    from services.fusion.frame import columns_of, fuse

    rows = []
    first_variant = next(iter(variants))  # OR does not depend on the variant: tallied once
    for g, c in itertools.product(gammas, confidences):
        alone = {k: MethodTally() for k in ("fpht", "uon", "fusion-or")}
        sweeps = {name: ThresholdSweep() for name in variants}
        for fr in frames:
            parts = {**fr.parts, "fpht": fr.fpht[g], "uon": fr.uon[c]}
            for name, over in variants.items():
                fused = fuse(parts, [], FusionConfig(**over))
                if name == first_variant:
                    alone["fusion-or"].add(fr.truth.match(fused.candidates_or), fr.objects)
                lane = select(fused.candidates, fused.in_corridor)  # off-corridor ones are reported apart
                sweeps[name].add(fr.truth.match(lane), lane["confidence"], fr.objects)
            alone["fpht"].add(fr.truth.match(firm(columns_of(fr.fpht[g]))), fr.objects)
            alone["uon"].add(fr.truth.match(columns_of(fr.uon[c])), fr.objects)
        summary = {k: {f: t.summary()[f] for f in ("detection_rate", "fp_per_frame", "frames_with_fp")}
                   for k, t in alone.items()}
        for name in variants:
            rows.append({"gamma": g, "uon_min_confidence": c, "variant": name, **summary,
                         "fusion-prob": sweeps[name].within_fp(fp_target)})
    return rows


def _parse_variants(items: list[str], grid: str | None) -> dict:
    """``defaults`` (FusionConfig as shipped), ``paper`` (PAPER_FUSION), the named variants, then
    every combination of ``grid``'s values (a JSON object field -> list), named by its settings."""
    from services.fusion.config import PAPER_FUSION

    out = {"defaults": {}, "paper": dict(PAPER_FUSION)}
    for s in items:
        name, _, js = s.partition("=")
        out[name] = json.loads(js)
    if grid:
        fields = json.loads(grid)
        for values in itertools.product(*fields.values()):
            over = dict(zip(fields, values))
            out[",".join(f"{k}={v}" for k, v in over.items())] = over
    return out


def _frames(args, gammas, confs) -> list[HeldOutFrame]:
    """The detector outputs of the held-out frames, from ``--cache`` when it holds the same
    frames, γs and confidences (the detectors then do not run again)."""
    import pickle
    from pathlib import Path

    from tqdm import tqdm

    from services.camera.laf import LafDataset
    from services.fpht.config import FphtConfig
    from services.stereo.config import StereoConfig
    from services.uon.config import UonConfig

    ds = LafDataset(args.data, args.split)
    refs = ds.frames()[: args.limit]
    fpht_over = {k: json.loads(v) for k, _, v in (s.partition("=") for s in args.fpht)}
    uon_over = {k: json.loads(v) for k, _, v in (s.partition("=") for s in args.uon)}
    key = {"data": str(Path(args.data).resolve()), "split": args.split, "frames": [str(r.name) for r in refs],
           "gammas": gammas, "confidences": confs, "fpht": fpht_over, "uon": uon_over}
    cache = Path(args.cache) if args.cache else None
    if cache is not None and cache.exists():
        with open(cache, "rb") as fh:
            stored = pickle.load(fh)
        if stored["key"] == key:
            return stored["frames"]
        print(f"{cache} holds other frames or settings; running the detectors again", file=sys.stderr)
    bar = tqdm(total=len(refs), desc="held-out frames", unit="frame")
    frames = collect(ds, refs, gammas, confs, StereoConfig(), UonConfig(**uon_over), FphtConfig(**fpht_over),
                     progress=lambda n: bar.update(1))
    bar.close()
    if cache is not None:
        with open(cache, "wb") as fh:
            pickle.dump({"key": key, "frames": frames}, fh)
    return frames


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="train")
    ap.add_argument("--limit", type=int, default=1000)
    ap.add_argument("--gammas", default="16,160")
    ap.add_argument("--uon-confidences", default="0.8")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=JSON",
                    help="FusionConfig overrides tried beside 'defaults' and 'paper'")
    ap.add_argument("--grid", default=None, metavar="JSON",
                    help='every combination of FusionConfig values, e.g. {"p_clip": [0.0001, 0.1]}')
    ap.add_argument("--fpht", action="append", default=[], metavar="FIELD=JSON",
                    help="FphtConfig override for every γ (e.g. columns_from_points=true)")
    ap.add_argument("--uon", action="append", default=[], metavar="FIELD=JSON",
                    help='UonConfig override (e.g. model_path="data/run2/uon.onnx")')
    ap.add_argument("--fp-target", type=float, default=0.5)
    ap.add_argument("--out", default=None)
    ap.add_argument("--cache", default=None, metavar="FILE",
                    help="keep the detector outputs here and reuse them (variants then cost seconds)")
    args = ap.parse_args(argv)
    if args.split == "test":
        print("refusing to tune on the test split", file=sys.stderr)
        return 2
    variants = _parse_variants(args.variant, args.grid)
    from services.fusion.config import FusionConfig
    for name, over in variants.items():
        FusionConfig(**over)  # a bad override fails here, before the detectors run
    gammas = [float(g) for g in args.gammas.split(",")]
    confs = [float(c) for c in args.uon_confidences.split(",")]
    frames = _frames(args, gammas, confs)
    rows = judge(frames, gammas, confs, variants, args.fp_target)
    for r in rows:
        p = r["fusion-prob"]
        print(f"γ {r['gamma']:5.0f} uon≥{r['uon_min_confidence']:.2f} {r['variant']}: "
              f"FPHT {100 * r['fpht']['detection_rate']:5.1f}/{r['fpht']['fp_per_frame']:.2f}  "
              f"UON {100 * r['uon']['detection_rate']:5.1f}/{r['uon']['fp_per_frame']:.2f}  "
              f"OR {100 * r['fusion-or']['detection_rate']:5.1f}/{r['fusion-or']['fp_per_frame']:.2f}  "
              f"Prob {100 * p['detection_rate']:5.1f}/{p['fp_per_frame']:.2f} at p ≥ {p['p_thresh']:.4f}",
              file=sys.stderr)
    best = max(rows, key=lambda r: r["fusion-prob"]["detection_rate"])
    doc = {"data": args.data, "split": args.split, "frames": len(frames), "fp_target": args.fp_target,
           "variants": variants, "best": best, "rows": rows}
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(doc, fh, indent=1)
    print(json.dumps({"frames": len(frames), "best": best}))
    return 0


if __name__ == "__main__":
    # run the imported module's main, so cached frames pickle as services.fusion.tune.HeldOutFrame
    from services.fusion.tune import main as _main

    raise SystemExit(_main())
