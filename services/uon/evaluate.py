"""Quick evaluation of a UON model on a Lost and Found style split (model card figures).

Runs the deployed path (onnxruntime, :func:`services.uon.pipeline.run_uon` with the frame's
disparity) and reports pixel figures (per-class IoU; obstacle-vs-free-space AP from
:class:`services.eval.pixel.PixelTally`) and the object-level figures of the UON stixels judged
by the metric of record (:class:`services.eval.metric.FrameTruth`: detection rate, false
positives per frame, frames with a false positive). ``lostcargo eval`` runs every channel; this
one exists so training can be judged without the rest of the pipeline, and training's
validation uses the same :class:`UonTally`.

    python -m services.uon.evaluate --data data/synth --split test [--model models/uon.onnx]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from proto.messages import UON_CLASSES
from services.eval.metric import FrameTruth, ignore_band_px
from services.eval.pixel import PixelTally
from services.uon.config import DEFAULT_MODEL, PAPER_STIXELS, UonConfig
from services.uon.labels import OBSTACLE, classes_from_labels

INPUT_WIDTH = UonConfig.model_fields["input_width"].default


class UonTally:
    """Validation figures of UON over frames, one frame at a time.

    Per-class IoU of the argmax (a confusion matrix), the AP of p(obstacle) on free-space ∪
    obstacle pixels, and the object-level counts of the UON stixels.
    """

    def __init__(self) -> None:
        n = len(UON_CLASSES)
        self.confusion = np.zeros((n, n), dtype=np.int64)  # [truth, prediction]
        self.pixel = PixelTally()
        self.frames = self.instances = self.detected = self.stixels = self.false_positives = 0
        self.frames_with_fp = 0

    def add(self, probs: np.ndarray, labels: np.ndarray, instances: np.ndarray, band_px: float,
            cols: dict[str, np.ndarray]) -> None:
        """One frame: ``probs`` (3, H, W) and stixels ``cols`` on the grid of ``labels`` (Lost and
        Found label ids), ``instances`` (H, W) ids, ``band_px`` the metric's ignore band."""
        self.add_pixels(probs, labels)
        self.add_objects(labels, instances, band_px, cols)

    def add_pixels(self, probs: np.ndarray, labels: np.ndarray) -> None:
        classes = classes_from_labels(labels)
        n = len(UON_CLASSES)
        if probs.ndim != 3 or probs.shape[0] != n or probs.shape[1:] != classes.shape:
            raise ValueError(f"probs {probs.shape} do not match labels {classes.shape}")
        pred = probs.argmax(axis=0)
        self.confusion += np.bincount(classes.ravel().astype(np.int64) * n + pred.ravel(),
                                      minlength=n * n).reshape(n, n)
        self.pixel.add(probs[OBSTACLE], labels)

    def add_objects(self, labels: np.ndarray, instances: np.ndarray, band_px: float,
                    cols: dict[str, np.ndarray]) -> None:
        truth = FrameTruth(labels, instances, band_px)
        match = truth.match(cols)
        ids = truth.instance_ids()
        self.frames += 1
        self.instances += len(ids)
        self.detected += len(match.detected & ids)
        self.stixels += len(match.tp)
        self.false_positives += match.n_fp
        self.frames_with_fp += match.n_fp > 0

    def iou(self) -> dict[str, float]:
        c = self.confusion
        inter = np.diag(c).astype(np.float64)
        union = c.sum(0) + c.sum(1) - np.diag(c)
        return {name: float(inter[i] / union[i]) if union[i] else float("nan") for i, name in enumerate(UON_CLASSES)}

    def summary(self) -> dict[str, float]:
        iou = self.iou()
        out: dict = {f"iou_{k}": v for k, v in iou.items()}
        known = [v for v in iou.values() if np.isfinite(v)]
        out["miou"] = float(np.mean(known)) if known else float("nan")
        pix = self.pixel.summary()
        out["ap_obstacle_vs_free"] = float("nan") if pix["ap"] is None else pix["ap"]
        out["fpr_at_95_tpr"] = float("nan") if pix["fpr_at_95_tpr"] is None else pix["fpr_at_95_tpr"]
        frames = max(1, self.frames)
        out.update({
            "frames": self.frames, "instances": self.instances,
            "detection_rate": self.detected / self.instances if self.instances else float("nan"),
            "fp_per_frame": self.false_positives / frames,
            "frames_with_fp_pct": 100.0 * self.frames_with_fp / frames,
            "stixels_per_frame": self.stixels / frames,
        })
        return out


def _frames(data: str, split: str, held_out_every: int | None, limit: int | None = None):
    """The dataset and the references of the frames to judge."""
    from services.camera.laf import LafDataset

    ds = LafDataset(data, split)
    refs = ds.frames()
    if held_out_every:
        refs = [r for i, r in enumerate(refs) if i % held_out_every == held_out_every - 1]
    return ds, refs[:limit] if limit else refs


def _truth(f) -> tuple[np.ndarray, np.ndarray, float]:
    """Labels, instances and ignore band (pixels) of a loaded frame."""
    inst = f.instances if f.instances is not None else np.zeros(f.labels.shape, np.int32)
    return f.labels, inst, ignore_band_px(f.camera.fx)


def data_sets(data: str | list[str], split: str) -> list[tuple[str, str]]:
    """(folder, split) pairs of ``data``: one folder or several, each ``DIR`` (of ``split``) or ``DIR:SPLIT``."""
    out = []
    for item in [data] if isinstance(data, str) else list(data):
        root, sep, own = str(item).rpartition(":")
        out.append((root, own) if sep and root and "/" not in own else (str(item), split))
    if not out:
        raise ValueError("no data folder to evaluate on")
    return out


def held_out_sets(data: str | list[str], who: str) -> list[tuple[str, str]]:
    """:func:`data_sets` of folders that choose something (split val unless named); a test split is
    refused, naming ``who`` asked (never tuned on)."""
    sets = data_sets(data, "val")
    for root, split in sets:
        if split == "test":
            raise ValueError(f"{who} {root}:{split}: a test split never chooses anything; use a held-out "
                             "val or train split")
    return sets


def evaluate(model_path: str, data: str | list[str], split: str = "test", limit: int | None = None,
             input_width: int = INPUT_WIDTH, threads: int = 2, progress: bool = True,
             held_out_every: int | None = None, **stixel_options) -> dict:
    """Figures of ``model_path`` on ``split`` of ``data``; UON stixels by the paper's rule
    (:data:`~services.uon.config.PAPER_STIXELS`) where ``stixel_options`` do not say otherwise.

    ``data`` may name several folders (each ``DIR`` or ``DIR:SPLIT``, see :func:`data_sets`): their
    frames are pooled into one set of figures (one pixel AP over all their pixels, not a mean of APs).
    ``held_out_every=N`` keeps only every N-th frame (index % N == N - 1): with ``split="train"``
    and the training's ``--val-every`` these are exactly the frames training held out, so stixel
    settings can be tuned without touching the test split.
    """
    from tqdm import tqdm

    from services.uon.config import resolve_model_path
    from services.uon.inference import load_checked, probs_at
    from services.uon.pipeline import run_uon

    cfg = UonConfig(model_path=model_path, input_width=input_width, intra_op_threads=threads,
                    **{**PAPER_STIXELS, **stixel_options})
    model = load_checked(resolve_model_path(model_path), cfg.providers, (threads, 1), input_width)
    sets = data_sets(data, split)
    frames = []
    for root, sp in sets:
        ds, refs = _frames(root, sp, held_out_every, limit)
        frames += [(ds, ref) for ref in refs]
    tally = UonTally()
    infer_ms = []
    for ds, ref in tqdm(frames, desc=f"evaluate {len(sets)} set(s)", unit="frame", disable=not progress):
        f = ds.load(ref)
        res = run_uon(model, f.left, f.camera, cfg, f.disparity, f.right)
        infer_ms.append(res.infer_ms)
        labels, inst, band = _truth(f)
        tally.add(probs_at(res.probs, labels.shape), labels, inst, band, res.columns)
    where = {"data": sets[0][0], "split": sets[0][1]} if len(sets) == 1 else {"data": [f"{r}:{sp}" for r, sp in sets]}
    out = {"model": str(model.path), **where, **tally.summary()}
    out["inference_median_ms"] = float(np.median(infer_ms)) if infer_ms else float("nan")
    return out


def sweep(model_path: str, data: str, split: str = "train", held_out_every: int | None = 10,
          input_width: int = INPUT_WIDTH, threads: int = 2, min_confidence=(0.0, 0.5, 0.6, 0.7, 0.8, 0.9),
          min_rows=(1, 2, 3), obstacle_fraction=(0.5, 0.25), stixel_width=(PAPER_STIXELS["stixel_width"],),
          progress: bool = True) -> list[dict]:
    """Object-level figures for a grid of stixel settings; the network runs once per frame.

    Meant for the held-out frames of the train split (never tune on the test split).
    """
    import itertools

    from tqdm import tqdm

    from services.uon.config import resolve_model_path
    from services.uon.inference import load_checked
    from services.uon.pipeline import stixels_from_probs

    model = load_checked(resolve_model_path(model_path), None, (threads, 1), input_width)
    ds, refs = _frames(data, split, held_out_every)
    cached = []
    for ref in tqdm(refs, desc="infer", unit="frame", disable=not progress):
        f = ds.load(ref)
        cached.append((model.predict(f.left, input_width), f.camera, f.disparity, _truth(f)))
    rows = []
    for sw, mc, mr, of in itertools.product(stixel_width, min_confidence, min_rows, obstacle_fraction):
        cfg = UonConfig(input_width=input_width, stixel_width=sw, min_confidence=mc, min_rows=mr,
                        obstacle_fraction=of)
        tally = UonTally()
        for probs, cam, disp, truth in cached:
            cols, _ = stixels_from_probs(probs, cam, cfg, disp)
            tally.add_objects(*truth, cols)
        s = tally.summary()
        rows.append({"stixel_width": sw, "min_confidence": mc, "min_rows": mr, "obstacle_fraction": of,
                     "detection_rate": s["detection_rate"] if s["instances"] else 0.0,
                     **{k: s[k] for k in ("fp_per_frame", "frames_with_fp_pct", "instances")}})
    return rows


def service_settings() -> dict:
    """The uon service's stixel settings and view (UonConfig's defaults) as :func:`evaluate` options."""
    cfg = UonConfig()
    return {"view": cfg.view, **{name: getattr(cfg, name) for name in PAPER_STIXELS}}


_UNSET = object()  # a stixel flag left out: the paper's value, or UonConfig's with --service


def _optional_float(text: str) -> float | None:
    """A number, or ``none`` for a setting that can be switched off."""
    return None if text.lower() == "none" else float(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=DEFAULT_MODEL)
    p.add_argument("--data", required=True, nargs="+",
                   help="Lost and Found style folder(s), each DIR or DIR:SPLIT; several are pooled into one set of figures")
    p.add_argument("--split", default="test", help="split of the folders that name none")
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--input-width", type=int, default=INPUT_WIDTH)
    # the paper's rule unless told otherwise (the service's tuned settings are UonConfig's: --service)
    for name, value in PAPER_STIXELS.items():
        kind = _optional_float if value is None else type(value)
        p.add_argument("--" + name.replace("_", "-"), type=kind, default=_UNSET,
                       help=f"default {value} (the paper's rule), with --service UonConfig's")
    p.add_argument("--service", action="store_true",
                   help="the uon service's stixel settings and view (UonConfig's defaults) where no flag says otherwise")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--view", choices=("full", "bands"), default=_UNSET,
                   help="full: the image at --input-width (default); bands: far band at the camera's resolution + "
                        "near band (the service's view)")
    p.add_argument("--temperature", type=float, default=1.0, help="softmax temperature (calibration)")
    p.add_argument("--held-out-every", type=int, default=None,
                   help="only every N-th frame (the frames `lostcargo train --val-every N` held out)")
    p.add_argument("--sweep", action="store_true", help="grid of stixel settings (use with --split train "
                                                        "--held-out-every N, never on test)")
    p.add_argument("--sweep-widths", default=str(PAPER_STIXELS["stixel_width"]),
                   help="stixel widths of the sweep, comma separated")
    a = p.parse_args(argv)
    base = service_settings() if a.service else {**PAPER_STIXELS, "view": "full"}
    for name in [*PAPER_STIXELS, "view"]:
        if getattr(a, name) is _UNSET:
            setattr(a, name, base[name])
    t0 = time.time()
    if a.sweep:
        if len(a.data) != 1:
            p.error("--sweep takes one --data folder")
        (root, split), = data_sets(a.data, a.split)
        grid = dict(stixel_width=tuple(int(x) for x in a.sweep_widths.split(",")))
        for row in sweep(a.model, root, split, a.held_out_every, a.input_width, a.threads, **grid):
            print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}))
        return 0
    res = evaluate(a.model, a.data, a.split, a.limit, a.input_width, a.threads, held_out_every=a.held_out_every,
                   view=a.view, temperature=a.temperature, **{name: getattr(a, name) for name in PAPER_STIXELS})
    res["wall_s"] = round(time.time() - t0, 1)
    json.dump(res, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
