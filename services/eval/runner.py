"""The evaluation loop: per frame, the detectors once and every method on top; the tallies of
Table I, Figs. 4-6 and the pixel-level figures; the report files.

The loop is independent of where results come from: ``detect(frame) -> FrameResult`` is given
(the real pipeline in :mod:`services.eval.command`, hand-made results in tests).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from services.eval.candidates import CandidateLog
from services.eval.candidates import FILE as CANDIDATES_FILE
from services.eval.metric import FrameTruth, MetricConfig, ignore_band_px
from services.eval.misses import MissSheet, contact_sheet
from services.eval.pixel import PixelTally
from services.eval.prior import FphtPriorTally
from services.eval.tally import GtObject, MethodTally, ThresholdSweep
from services.fusion.config import FusionConfig

SWEEP_THRESHOLDS = tuple(round(t, 2) for t in np.arange(0.0, 1.0001, 0.05))
SWEEP_PRIORS = (0.001, 0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9)

# name -> (row label of Table I, geometric, semantic); in the paper's row order
METHOD_INFO = {
    "stixels": ("Stixels", True, False),
    "semantic-stixels": ("Sem. Stixels", True, True),
    "fpht": ("FPHT-Stixels", True, False),
    "uon": ("UON-Stixels", False, True),
    "fusion-and": ("Fusion-AND", True, True),
    "fusion-or": ("Fusion-OR", True, True),
    "fusion-prob": ("Fusion-Prob", True, True),
    "fusion-prob-paper": ("Fusion-Prob, paper's fusion settings", True, True),
}
# the paper's Table I: detection rate %, FP per frame, % frames with FP
PAPER_TABLE = {
    "stixels": (17.7, 41.621, 60.0),
    "semantic-stixels": (15.5, 1.558, 8.9),
    "fpht": (55.4, 0.573, 28.0),
    "uon": (73.8, 0.103, 5.3),
    "fusion-and": (42.1, 0.009, 0.3),
    "fusion-or": (84.1, 0.669, 30.4),
    "fusion-prob": (82.8, 0.496, 24.4),
}


@dataclass
class FrameResult:
    """What the detectors produced for one frame, in the label image's pixels."""

    methods: dict[str, dict]  # method -> stixel columns
    candidates: dict | None = None  # Fusion-Prob candidates with their confidence (for Fig. 6)
    obstacle_score: np.ndarray | None = None  # (H, W) p(obstacle) of UON on the label grid
    timings_ms: dict[str, float] | None = None


def gt_objects(frame) -> list[GtObject]:
    """The frame's ground-truth instances as the metric needs them."""
    return [GtObject(int(o.instance_id), float(o.distance_m), float(o.height_m), float(o.height_px))
            for o in frame.instances_gt()]


class Evaluation:
    def __init__(self, methods: Iterable[str], metric: MetricConfig = MetricConfig(),
                 thresholds=SWEEP_THRESHOLDS, fusion_prior: float | None = None, fusion_thresh: float | None = None,
                 sheet: MissSheet | None = None) -> None:
        """``fusion_prior`` / ``fusion_thresh``: p_UOpr the candidates' confidences were computed
        with and the working threshold (for the sweep over the prior). ``sheet`` collects why
        each miss is missed (frames given with their left image). None: FusionConfig's defaults."""
        self.methods = list(methods)
        self.sheet = sheet
        self.fusion_prior = FusionConfig().p_prior if fusion_prior is None else fusion_prior
        self.fusion_thresh = FusionConfig().p_thresh if fusion_thresh is None else fusion_thresh
        self.metric = metric
        self.thresholds = tuple(thresholds)
        self.tallies = {m: MethodTally() for m in self.methods}
        self.sweep = ThresholdSweep()
        self.candidates = CandidateLog()
        self.pixel = PixelTally()
        self.fpht_prior = FphtPriorTally()
        self.frames = 0
        self.frame_names: list[str] = []  # in evaluation order (the instances' frame indices point here)
        self.skipped = 0  # frames without a result (a recording's frame that was never fused)
        self.timings: dict[str, list[float]] = {}

    def add(self, labels: np.ndarray, instances: np.ndarray, fx_px: float, objects: list[GtObject],
            result: FrameResult, left: np.ndarray | None = None, name: str = "") -> None:
        """Judge one frame. ``fx_px``: focal length of the label image (sets the ignore band);
        ``left`` and ``name``: the frame's left image and name, for the miss sheet."""
        missing = [name for name in self.methods if name not in result.methods]
        if missing:
            raise KeyError(f"method(s) {missing} produced no result (have {sorted(result.methods)})")
        truth = FrameTruth(labels, instances, ignore_band_px(fx_px, self.metric.ignore_band_deg), self.metric)
        self.frames += 1
        self.frame_names.append(name)
        matches = {method: truth.match(result.methods[method]) for method in self.methods}
        for method, match in matches.items():
            self.tallies[method].add(match, objects)
            if method == "fpht":
                self.fpht_prior.add(result.methods[method], match.tp, match.fp)
        cand_match = None
        if result.candidates is not None:
            cand_match = truth.match(result.candidates)
            self.sweep.add(cand_match, result.candidates["confidence"], objects)
            self.candidates.add(self.frames - 1, result.candidates, cand_match, objects)
        if result.obstacle_score is not None:
            self.pixel.add(result.obstacle_score, labels)
        for k, v in (result.timings_ms or {}).items():
            self.timings.setdefault(k, []).append(v)
        if self.sheet is not None and left is not None:
            self.sheet.add(name, left, truth, objects, result, matches, cand_match)

    def metrics(self, dataset: str, split: str) -> dict:
        objects = self.tallies[self.methods[0]].objects if self.methods else 0
        out = {
            "dataset": dataset, "split": split, "frames": self.frames, "frames_without_result": self.skipped,
            "objects": objects, "frame_names": self.frame_names,
            "methods": {m: t.summary() for m, t in self.tallies.items()},
            "metric": {"fp_overlap": self.metric.fp_overlap, "tp_overlap": self.metric.tp_overlap,
                       "ignore_band_deg": self.metric.ignore_band_deg},
        }
        if self.sweep.frames:
            out["threshold_sweep"] = {"method": "fusion-prob", "curve": self.sweep.curve(self.thresholds)}
            out["prior_sweep"] = {"method": "fusion-prob", "p_thresh": self.fusion_thresh,
                                  "curve": self.sweep.prior_curve(SWEEP_PRIORS, self.fusion_thresh, self.fusion_prior)}
        if "fpht" in self.tallies:
            out["fpht_prior"] = self.fpht_prior.summary()
        if self.pixel.pos.sum() or self.pixel.neg.sum():
            out["pixel"] = {"score": "uon p(obstacle)", "pixels": "free space ∪ obstacle", **self.pixel.summary()}
        if self.sheet is not None:
            out["misses"] = self.sheet.summary()
        if self.timings:
            out["timings_ms_median"] = {k: float(np.median(v)) for k, v in self.timings.items()}
        return out


def table_markdown(metrics: dict) -> str:
    """Table I in the paper's layout, measured, and the paper's values beside it."""
    tick = {True: "✓", False: "✗"}
    head = ("|  | geom. | sem. | Detection Rate [%] | FP per frame | % frames with FP | "
            "paper: Detection Rate [%] | paper: FP per frame | paper: % frames with FP |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    # the paper's rows in its order, then any method the paper does not have
    order = [n for n in METHOD_INFO if n in metrics["methods"]] + [n for n in metrics["methods"] if n not in METHOD_INFO]
    rows = []
    for name in order:
        s = metrics["methods"][name]
        figures = f"{100 * s['detection_rate']:.1f} | {s['fp_per_frame']:.3f} | {100 * s['frames_with_fp']:.1f}"
        if name in METHOD_INFO:
            label, geom, sem = METHOD_INFO[name]
            p = PAPER_TABLE.get(name)
            paper = f"{p[0]:.1f} | {p[1]:.3f} | {p[2]:.1f}" if p else "– | – | –"
            rows.append(f"| {label} | {tick[geom]} | {tick[sem]} | {figures} | {paper} |")
        else:
            rows.append(f"| {name} | | | {figures} | | | |")
    caption = (f"Measured on {metrics['dataset']} ({metrics['split']}): {metrics['frames']} frames, "
               f"{metrics['objects']} obstacle instances. Paper: Lost and Found test set (Ramos et al., Table I).\n\n")
    px = metrics.get("pixel")
    pixel = ""
    if px and px.get("ap") is not None:
        pixel = (f"\nPixel level (UON p(obstacle), free space ∪ obstacle pixels): AP {100 * px['ap']:.1f} %, "
                 f"FPR at 95 % TPR {100 * px['fpr_at_95_tpr']:.1f} %.\n")
    def display_name(name: str) -> str:
        return METHOD_INFO[name][0] if name in METHOD_INFO else name

    spans = [f"{display_name(n)} {100 * ci[0]:.0f}–{100 * ci[1]:.0f}"
             for n in order if (ci := metrics["methods"][n].get("detection_rate_ci95"))]
    interval = ("\n95 % intervals of the detection rates, frames resampled (bootstrap): " + ", ".join(spans) + " %.\n"
                if spans else "")
    paired = metrics.get("paired_with")
    gaps = [f"{display_name(n)} {100 * g['gap']:+.1f} "
            f"({100 * g['gap_ci95'][0]:+.0f} to {100 * g['gap_ci95'][1]:+.0f})"
            for n in order if paired and (g := paired["methods"].get(n))]
    if gaps:
        n_pairs = max(g["instances"] for g in paired["methods"].values())
        interval += (f"\nDetection rate here minus {paired['report']}, the same {n_pairs} instances paired "
                     f"(frames by {paired['paired_by']}; points, 95 % interval, frames resampled in both at once): "
                     + ", ".join(gaps) + ".\n")
    misses = metrics.get("misses")
    why = ""
    if misses:
        reasons = ", ".join(f"{k} {v}" for k, v in misses["miss_reasons"].items()) or "none"
        fps = ", ".join(f"{k} {v}" for k, v in misses["false_positives_by_channel"].items()) or "none"
        why = (f"\n{misses['method']}: {misses['misses']} missed instances ({reasons}); "
               f"{misses['false_positives']} false positives by channel ({fps}). Every one in misses.json.\n")
    return caption + head + "\n".join(rows) + "\n" + pixel + interval + why


def _rate_or_none(v):
    return None if v is None else float(v)


def write_plots(metrics: dict, out: Path) -> list[Path]:
    """Fig. 4 (distance, integrated solid / per bin dashed), Fig. 5 (height in px), Fig. 6 (sweep)."""
    from services.eval.plots import Series, line_chart, save

    paths = []
    methods = [m for m in METHOD_INFO if m in metrics["methods"]] + \
              [m for m in metrics["methods"] if m not in METHOD_INFO]
    series = []
    for name in methods:
        bins = metrics["methods"][name]["by_distance"]
        x = [b["max_m"] if b["max_m"] is not None else b["min_m"] + 10 for b in bins]
        mid = [(b["min_m"] + (b["max_m"] if b["max_m"] is not None else b["min_m"] + 10)) / 2 for b in bins]
        series.append(Series(name, x, [_rate_or_none(b["detection_rate_cumulative"]) for b in bins]))
        series.append(Series(name + " (bin)", mid, [_rate_or_none(b["detection_rate"]) for b in bins], dashed=True))
    img = line_chart(series, "distance [m]", "detection rate", title="Fig. 4: detection rate over distance",
                     x_range=(0, 110), y_range=(0, 1), size=(860, 520))
    paths.append(out / "fig4_detection_rate_over_distance.png")
    save(img, paths[-1])

    series = []
    for name in methods:
        bins = metrics["methods"][name]["by_height_px"]
        x = [b["min_px"] for b in bins]
        series.append(Series(name, x, [_rate_or_none(b["detection_rate_from"]) for b in bins], markers=True))
    img = line_chart(series, "object height in the image [px] (objects at least this tall)", "detection rate",
                     title="Fig. 5: integrated detection rate over height/distance", x_range=(0, 100),
                     y_range=(0, 1), size=(860, 520))
    paths.append(out / "fig5_detection_rate_over_height.png")
    save(img, paths[-1])

    sweep = metrics.get("threshold_sweep")
    if sweep:
        curve = sweep["curve"]
        fp = [c["fp_per_frame"] for c in curve]
        dr = [c["detection_rate"] for c in curve]
        prior = metrics.get("prior_sweep", {}).get("curve", [])
        series = [Series("fusion-prob", fp, dr, markers=True)]
        if prior:
            series.append(Series("p_UOpr sweep", [c["fp_per_frame"] for c in prior],
                                 [c["detection_rate"] for c in prior], dashed=True, color=(40, 40, 40)))
        img = line_chart(series, "false positives per frame",
                         "detection rate", title="Fig. 6: Fusion-Prob over p_thresh (0 ... 1) and p_UOpr",
                         x_range=(0, max(max(fp) * 1.05, 0.1)), y_range=(0, 1), size=(860, 520))
        paths.append(out / "fig6_detection_rate_vs_fp.png")
        save(img, paths[-1])
    return paths


def write_sheet(sheet: MissSheet, out: Path) -> dict[str, Path]:
    """misses.json (every miss and false positive) and the two contact sheets."""
    files = {"misses": out / "misses.json"}
    files["misses"].write_text(json.dumps(sheet.document(), indent=1, allow_nan=True) + "\n")
    for name, tiles in (("misses_sheet", sheet.miss_tiles), ("false_positives_sheet", sheet.fp_tiles)):
        img = contact_sheet(tiles)
        if img is not None:
            files[name] = out / f"{name}.png"
            cv2.imwrite(str(files[name]), np.ascontiguousarray(img[..., ::-1]))
    return files


# what a report holds only when its methods give it (the miss sheet needs UON, FPHT and Fusion-Prob;
# a contact sheet needs a miss or a false positive to show; Fig. 6 the Fusion-Prob sweep)
# (and candidates.npz the Fusion-Prob candidates)
OPTIONAL_REPORT_FILES = ("misses.json", "misses_sheet.png", "false_positives_sheet.png", "fig6_detection_rate_vs_fp.png",
                         CANDIDATES_FILE)


def write_report(metrics: dict, out: Path, sheet: MissSheet | None = None,
                 candidates: CandidateLog | None = None) -> dict[str, Path]:
    """The report's files in ``out``; an optional file this report does not hold is removed, so
    that a folder reused for another run never shows the earlier run's sheets as this one's.
    ``candidates``: the Fusion-Prob candidates' cues (services/eval/candidates.py), when there are any."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"metrics": out / "metrics.json", "table": out / "table.md"}
    if sheet is not None:
        files.update(write_sheet(sheet, out))
    if candidates is not None and candidates.frames:
        files["candidates"] = candidates.save(out / CANDIDATES_FILE)
    files["metrics"].write_text(json.dumps(metrics, indent=2, allow_nan=False, default=_json_default) + "\n")
    files["table"].write_text(table_markdown(metrics))
    for p in write_plots(metrics, out):
        files[p.stem] = p
    written = set(files.values())
    for name in OPTIONAL_REPORT_FILES:
        if out / name not in written:
            (out / name).unlink(missing_ok=True)
    return files


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def upsample_score(score: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(h, w) score on the processing grid → (H, W) label grid, bilinear."""
    if score.shape == tuple(shape):
        return score
    return cv2.resize(np.asarray(score, np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def run_frames(frames: Iterable, detect: Callable, evaluation: Evaluation, progress=None,
               truth: Callable = lambda item: item) -> Evaluation:
    """Feed frames: ``detect(item)`` gives a FrameResult (None: no result, counted as skipped) and
    ``truth(item)`` the object with ``labels``, ``instances``, ``camera``, ``instances_gt()``."""
    for item in frames:
        result = detect(item)
        frame = truth(item)
        if result is None:
            evaluation.skipped += 1
        else:
            evaluation.add(np.asarray(frame.labels), np.asarray(frame.instances), float(frame.camera.fx),
                           gt_objects(frame), result, left=getattr(frame, "left", None),
                           name=getattr(getattr(frame, "ref", None), "stem", ""))
        if progress is not None:
            progress.update(1)
    return evaluation


__all__ = ["Evaluation", "FrameResult", "METHOD_INFO", "PAPER_TABLE", "SWEEP_THRESHOLDS", "gt_objects",
           "run_frames", "table_markdown", "upsample_score", "write_plots", "write_report"]
