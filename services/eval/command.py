"""`lostcargo eval`: object-level evaluation of every method on a Lost and Found style folder.

Per frame the detectors (SGM, UON, FPHT) run once in-process and every method is formed on top;
the report folder gets metrics.json, table.md (Table I) and the plots of Figs. 4-6.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import logging
import pathlib
import sys

log = logging.getLogger("lostcargo.eval")

DEFAULT_METHODS = ("fpht", "uon", "fusion-and", "fusion-or", "fusion-prob")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", help="dataset root (leftImg8bit/, rightImg8bit/, gtCoarse/, ...)")
    source.add_argument("--replay", metavar="IN.mcap",
                        help="a recording with ground truth (lostcargo record): the channels' recorded outputs are "
                             "scored as the running system published them; a recording of camera frames only is "
                             "run through the services' steps")
    parser.add_argument("--split", default="test", help="split folder (default test)")
    parser.add_argument("--methods", nargs="+", default=None,
                        help=f"methods to evaluate (default {' '.join(DEFAULT_METHODS)} plus the stixel "
                             "baselines where built); comma-separated also accepted")
    parser.add_argument("--limit", type=int, default=None, help="evaluate the first N frames only")
    parser.add_argument("--out", required=True, help="report folder")
    parser.add_argument("--model", default=None, help="UON ONNX model (default: the UON config's model_path)")
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    parser.add_argument("--width", type=int, default=None,
                        help="processing width of SGM, UON and FPHT, px (default: the services' configs, 1024)")
    parser.add_argument("--p-thresh", type=float, default=None, help="Fusion-Prob threshold (default: the fusion config's p_thresh)")
    parser.add_argument("--set", action="append", default=[], metavar="SERVICE.FIELD=JSON",
                        help="config override for stereo, uon, fpht or fusion, e.g. --set uon.stixel_width=4 (repeatable)")
    parser.add_argument("--stixels-out", default=None, metavar="FILE.jsonl",
                        help="also write every frame's published stixel messages (uon, fpht, fusion), one JSON "
                             "line per frame, as the running system would publish them")
    parser.add_argument("--paired-with", default=None, metavar="REPORT",
                        help="an earlier report on the same scenes (its folder or metrics.json), e.g. the other "
                             "style's test split: every method's detection rate here minus there, paired "
                             "instance by instance, with a 95 %% interval, in metrics.json and table.md")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def channel_configs(items: list[str], p_thresh: float | None) -> dict:
    """``--set SERVICE.FIELD=JSON`` items → validated config models of the in-process channels."""
    from services.fpht.config import FphtConfig
    from services.fusion.config import FusionConfig
    from services.stereo.config import StereoConfig
    from services.uon.config import UonConfig

    models = {"stereo": StereoConfig, "uon": UonConfig, "fpht": FphtConfig, "fusion": FusionConfig}
    raw: dict[str, dict] = {name: {} for name in models}
    if p_thresh is not None:
        raw["fusion"]["p_thresh"] = p_thresh
    for item in items:
        target, sep, value = item.partition("=")
        service, dot, field = target.partition(".")
        if not sep or not dot or service not in models:
            raise SystemExit(f"--set expects SERVICE.FIELD=JSON with SERVICE one of {', '.join(models)}, got {item!r}")
        try:
            raw[service][field] = json.loads(value)
        except json.JSONDecodeError:
            raw[service][field] = value
    try:
        return {name: models[name].model_validate(raw[name]) for name in models}
    except ValueError as exc:  # pydantic names the field
        raise SystemExit(f"lostcargo eval: invalid --set: {exc}") from None


def parse_methods(raw: list[str] | None, available: list[str]) -> list[str]:
    """Method list from the flag (space or comma separated); unknown names are an error."""
    if not raw:
        return list(available)
    names = [n.strip() for item in raw for n in item.split(",") if n.strip()]
    unknown = [n for n in names if n not in available]
    if unknown:
        raise SystemExit(f"unknown method(s) {', '.join(unknown)}; this build has {', '.join(available)}")
    return names


def stixel_record(result) -> dict:
    """One frame's published stixel messages as a JSON-able dict (``--stixels-out``)."""
    header = result.stixels["fusion"].header
    return {"source": header.source, "frame_id": header.frame_id,
            **{name: {"degraded": f.degraded, "missing": list(f.missing), "stixels": f.rows()}
               for name, f in result.stixels.items()}}


def make_detector(pipe, sink=None):
    """frame → FrameResult in the label image's pixels: the frame replayed through the services'
    steps as the camera would publish it (frame ids in evaluation order). ``sink`` gets every
    frame's :func:`stixel_record`."""
    from services.camera.sources import stereo_message
    from services.eval.runner import FrameResult, upsample_score

    frame_ids = itertools.count()

    def detect(frame):
        r = pipe.run_frame(stereo_message(frame, next(frame_ids), 0))
        if sink is not None:
            sink(stixel_record(r))
        score = r.obstacle_score()
        score = upsample_score(score, frame.labels.shape) if score is not None else None
        return FrameResult(methods=r.methods, candidates=r.candidates, obstacle_score=score,
                           timings_ms=r.timings_ms)

    return detect


def dataset_frames(args) -> tuple[str, int, object]:
    """(dataset name, frame count, frame iterator) of ``--data``."""
    from services.camera.laf import LafDataset

    root = pathlib.Path(args.data)
    if not root.is_dir():
        raise SystemExit(f"--data {root} is not a folder")
    try:
        dataset = LafDataset(root, args.split)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"lostcargo eval: {exc}") from None
    refs = list(dataset.frames())
    if args.limit is not None:
        refs = refs[: max(args.limit, 0)]
    if not refs:
        raise SystemExit(f"no frames in {root} split {args.split!r}")
    return str(root), len(refs), (dataset.load(ref) for ref in refs)


def recording_frames(args):
    """(frame count, (camera message, frame) iterator) of ``--replay``."""
    from services.eval.replay import replayed_frames
    from services.record.reader import open_recording

    with open_recording(args.replay) as rec:
        n = rec.count(["camera.stereo"]) if "camera.stereo" in rec.streams else 0
        has_outputs = "fusion.stixels" in rec.streams
    if n == 0:
        raise SystemExit(f"lostcargo eval: {args.replay} holds no camera.stereo frames")
    if args.limit is not None:
        n = min(n, max(args.limit, 0))
    return n, has_outputs, itertools.islice(replayed_frames(args.replay), n)


def recorded_detector(args, fusion):
    """(source, frame_id) → FrameResult from the recorded channel outputs."""
    from services.eval.replay import methods_of, recorded_outputs
    from services.eval.runner import FrameResult, upsample_score
    from services.uon.inference import dequantise

    outputs = recorded_outputs(args.replay)

    def detect(pair):
        msg, frame = pair
        rec = outputs.get((msg.header.source, msg.header.frame_id))
        if rec is None or "fusion" not in rec.stixels:
            return None
        score = None if rec.obstacle_u8 is None else upsample_score(dequantise(rec.obstacle_u8), frame.labels.shape)
        return FrameResult(methods=methods_of(rec, fusion), obstacle_score=score)

    return detect


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from services.eval.misses import MissSheet
    from services.eval.runner import Evaluation, run_frames, write_report
    from services.fusion.pipeline import METHODS, PROB_VARIANTS, Pipeline

    cfgs = channel_configs(args.set, args.p_thresh)
    fusion = cfgs["fusion"]
    paired_with = None
    if args.paired_with:  # read before the long run: a wrong path fails now, not after it
        from services.eval.paired import load_report
        try:
            paired_with = load_report(args.paired_with)
        except ValueError as exc:
            raise SystemExit(f"lostcargo eval: --paired-with {exc}") from None
    recorded = False
    if args.replay:
        try:
            total, recorded, pairs = recording_frames(args)
        except ValueError as exc:  # RecordingError names the file and the problem
            raise SystemExit(f"lostcargo eval: {exc}") from None
        name = str(args.replay)
        frames = (frame for _, frame in pairs) if not recorded else pairs
    else:
        name, total, frames = dataset_frames(args)
    pipe = None
    if not recorded:
        try:
            pipe = Pipeline.build(args.model, stereo_cfg=cfgs["stereo"], uon_cfg=cfgs["uon"], fpht_cfg=cfgs["fpht"],
                                  fusion_cfg=fusion, threads=args.threads, processing_width=args.width,
                                  prob_variants=PROB_VARIANTS)
        except (ValueError, OSError) as exc:
            raise SystemExit(f"lostcargo eval: {exc}") from None
    available = list(METHODS) + (list(pipe.variants) + list(pipe.extra) if pipe else [])
    methods = parse_methods(args.methods, available)

    sheet = MissSheet("fusion-prob") if {"uon", "fpht", "fusion-prob"} <= set(methods) else None
    evaluation = Evaluation(methods, fusion_prior=fusion.p_prior, fusion_thresh=fusion.p_thresh, sheet=sheet)
    with contextlib.ExitStack() as stack:
        sink = None
        if args.stixels_out:
            pathlib.Path(args.stixels_out).parent.mkdir(parents=True, exist_ok=True)
            out = stack.enter_context(open(args.stixels_out, "w"))
            sink = lambda rec: out.write(json.dumps(rec, allow_nan=True) + "\n")  # noqa: E731 - inf distances stay inf
        bar = stack.enter_context(tqdm(total=total, desc="eval", unit="frame", disable=args.no_progress,
                                       file=sys.stderr))
        detect = recorded_detector(args, fusion) if recorded else make_detector(pipe, sink)
        try:
            run_frames(frames, detect, evaluation, progress=bar,
                       truth=(lambda pair: pair[1]) if recorded else (lambda frame: frame))
        except ValueError as exc:  # a recording that turns out damaged or without ground truth
            raise SystemExit(f"lostcargo eval: {exc}") from None
    metrics = evaluation.metrics(dataset=name, split=args.split if not args.replay else "recording")
    if paired_with is not None:
        from services.eval.paired import paired_report
        metrics["paired_with"] = paired_report(metrics, paired_with, args.paired_with)
    if evaluation.skipped:
        print(f"{evaluation.skipped} recorded camera frame(s) had no fused output and are not scored",
              file=sys.stderr)
    files = write_report(metrics, pathlib.Path(args.out), sheet, evaluation.candidates)
    for name in methods:
        s = metrics["methods"][name]
        print(f"{name:18s} detection {100 * s['detection_rate']:5.1f} %  FP/frame {s['fp_per_frame']:.3f}  "
              f"frames with FP {100 * s['frames_with_fp']:5.1f} %")
    print(f"report: {', '.join(str(p) for p in files.values())}")
    return 0
