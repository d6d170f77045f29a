"""Int8 quantisation of the UON model with onnxruntime, and its measurement against the float model.

``quantize`` writes a statically quantised copy of an ONNX UON model: activation ranges are
calibrated on the network inputs of held-out TRAIN-split frames, exactly as the service feeds them
(the whole image at ``input_width`` and the bands view's two bands, recorded through
:func:`services.uon.pipeline.heatmap_probs`), never on the test split. Weights are int8 (per
tensor, or per channel), activations uint8, in the QDQ or the QOperator format; the input
normalisation and the softmax stay float (only the op types in ``--ops`` are quantised). ``--dynamic`` writes a dynamically
quantised model instead (no calibration).

``compare`` runs the float and the quantised model on the same frames (loaded once) and reports,
per model and view, the pixel AP of p(obstacle) on free-space ∪ obstacle pixels and the FPR at
95 % TPR (:class:`services.eval.pixel.PixelTally`), the UON stixels' object figures, and the largest
difference between the two heat maps.

    lostcargo quantize --calib data/calib2048 --split train --frames 7 [--out models/uon_int8.onnx]
    lostcargo quantize --compare data/testB2048 --views full,bands [--out models/uon_int8.onnx]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import sys
import tempfile
import time

import numpy as np

from services.uon.config import FLOAT_MODEL, INT8_MODEL, UonConfig, resolve_model_path
from services.uon.inference import SOURCE_KEY, SOURCE_SHA_KEY, UonModel, file_sha256

# op types quantised by default: the convolutions with their ReLUs, the residual adds and the decoder's
# upsampling and skip concatenations, so the tensors stay uint8 between them (Conv and Add alone:
# no faster than float, the Quantize/DequantizeLinear pairs at every Resize and Concat ate the gain)
DEFAULT_OPS = ("Conv", "Add", "Resize", "Concat", "Relu")
VIEWS = ("full", "bands")


class RecordingModel(UonModel):
    """A float UON model that keeps a copy of every network input it runs (the calibration set)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.inputs: list[np.ndarray] = []

    def run(self, batch: np.ndarray) -> np.ndarray:
        self.inputs.append(np.ascontiguousarray(batch, dtype=np.float32).copy())
        return super().run(batch)


def calibration_inputs(model_path: str | pathlib.Path, data: str, split: str = "train", frames: int = 16,
                       views: tuple[str, ...] = VIEWS, cfg: UonConfig | None = None) -> list[np.ndarray]:
    """The network inputs (1, 3, h, w) float32 of the first ``frames`` frames of ``split`` of ``data``,
    for every view in ``views``, made by the service's own pre-processing."""
    from services.camera.laf import LafDataset
    from services.uon.pipeline import heatmap_probs

    if split == "test":
        raise ValueError("calibration on the test split would leak it into the measurement; use a train split")
    cfg = cfg or UonConfig()
    ds = LafDataset(data, split)
    refs = ds.frames()[:frames]
    if not refs:
        raise ValueError(f"no frames in split {split!r} of {data}")
    rec = RecordingModel(resolve_model_path(model_path), ["CPUExecutionProvider"], (1, 1), cfg.input_width)
    for ref in refs:
        f = ds.load(ref)
        for view in views:
            heatmap_probs(rec, f.left, f.camera, cfg.model_copy(update={"view": view}))
    return rec.inputs


class _Reader:
    """onnxruntime CalibrationDataReader over a list of input arrays."""

    def __init__(self, inputs: list[np.ndarray]):
        self._inputs = inputs
        self._i = 0

    def get_next(self):
        if self._i >= len(self._inputs):
            return None
        self._i += 1
        return {"image": self._inputs[self._i - 1]}

    def rewind(self) -> None:
        self._i = 0


def quantize(model_path: str | pathlib.Path, out: str | pathlib.Path, calib: str | None = None,
             split: str = "train", frames: int = 16, fmt: str = "qdq", per_channel: bool = False,
             method: str = "percentile", ops: tuple[str, ...] = DEFAULT_OPS, dynamic: bool = False,
             reduce_range: bool = False, views: tuple[str, ...] = ("full",)) -> dict:
    """Write the int8 model to ``out``; returns what was done (settings, calibration size, seconds).

    The defaults are the shipped recipe (models/MODEL_CARD.md, Quantisation): QDQ, per-tensor weight
    scales, activation ranges at the 99.999th percentile of the full view's inputs. The histogram
    methods (percentile, entropy) need inputs of one size, so one view; minmax takes both."""
    from onnxruntime.quantization import (CalibrationMethod, QuantFormat, QuantType, quantize_dynamic,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    t0 = time.time()
    src = resolve_model_path(model_path)
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    info: dict = {"model": str(src), "out": str(out), "dynamic": dynamic, "per_channel": per_channel,
                  "ops": list(ops), "reduce_range": reduce_range}
    with tempfile.TemporaryDirectory() as tmp:
        pre = pathlib.Path(tmp) / "pre.onnx"
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=False)
        if dynamic:
            quantize_dynamic(str(pre), str(out), per_channel=per_channel, reduce_range=reduce_range,
                             weight_type=QuantType.QInt8, op_types_to_quantize=list(ops))
        else:
            if not calib:
                raise ValueError("static quantisation needs calibration frames (--calib DIR --split train)")
            if method != "minmax" and len(views) != 1:
                raise ValueError(f"{method} calibration needs inputs of one size: give one view, not {views}")
            inputs = calibration_inputs(src, calib, split, frames, views)
            info.update(calib=str(calib), split=split, frames=frames, views=list(views),
                        calibration_inputs=len(inputs), format=fmt, method=method)
            methods = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
                       "percentile": CalibrationMethod.Percentile}
            with contextlib.redirect_stdout(sys.stderr):  # onnxruntime prints its progress on stdout
                quantize_static(str(pre), str(out), _Reader(inputs),
                                quant_format=QuantFormat.QDQ if fmt == "qdq" else QuantFormat.QOperator,
                                op_types_to_quantize=list(ops), per_channel=per_channel,
                                reduce_range=reduce_range, activation_type=QuantType.QUInt8,
                                weight_type=QuantType.QInt8, calibrate_method=methods[method],
                                extra_options={"CalibMaxIntermediateOutputs": 8})
    _copy_metadata(src, out, info)
    info["bytes"] = out.stat().st_size
    info["seconds"] = round(time.time() - t0, 1)
    return info


def _copy_metadata(src: pathlib.Path, out: pathlib.Path, info: dict) -> None:
    """The float model's metadata (architecture, epoch, ...) plus how the copy was quantised."""
    import onnx

    meta = {p.key: p.value for p in onnx.load(str(src), load_external_data=False).metadata_props}
    model = onnx.load(str(out))
    have = {p.key for p in model.metadata_props}
    for k, v in meta.items():
        if k not in have:
            model.metadata_props.add(key=k, value=v)
    model.metadata_props.add(key="quantisation", value=json.dumps(
        {k: v for k, v in info.items() if k not in ("out", "model")}))
    model.metadata_props.add(key=SOURCE_KEY, value=src.name)
    model.metadata_props.add(key=SOURCE_SHA_KEY, value=file_sha256(src))
    onnx.save(model, str(out))


def compare(float_path: str, int8_path: str, data: str, split: str = "test", limit: int | None = None,
            views: tuple[str, ...] = ("full",), threads: int = 1, progress: bool = True) -> dict:
    """Pixel AP / FPR@95 and stixel figures of the float and the int8 model on the same frames."""
    from tqdm import tqdm

    from services.camera.laf import LafDataset
    from services.eval.metric import ignore_band_px
    from services.uon.evaluate import UonTally
    from services.uon.inference import load_checked, probs_at
    from services.uon.pipeline import run_uon

    cfg0 = UonConfig()
    models = {"float": load_checked(resolve_model_path(float_path), ["CPUExecutionProvider"], (threads, 1)),
              "int8": load_checked(resolve_model_path(int8_path), ["CPUExecutionProvider"], (threads, 1))}
    ds = LafDataset(data, split)
    refs = ds.frames()[:limit] if limit else ds.frames()
    tallies = {(m, v): UonTally() for m in models for v in views}
    diff = {v: [] for v in views}
    for ref in tqdm(refs, desc=f"compare {data}", unit="frame", disable=not progress):
        f = ds.load(ref)
        inst = f.instances if f.instances is not None else np.zeros(f.labels.shape, np.int32)
        band = ignore_band_px(f.camera.fx)
        for v in views:
            cfg = cfg0.model_copy(update={"view": v})
            probs = {}
            for name, model in models.items():
                res = run_uon(model, f.left, f.camera, cfg, f.disparity, f.right)
                probs[name] = res.probs
                tallies[name, v].add(probs_at(res.probs, f.labels.shape), f.labels, inst, band, res.columns)
            diff[v].append(float(np.abs(probs["float"][1] - probs["int8"][1]).max()))
    out: dict = {"data": str(data), "split": split, "frames": len(refs), "float": str(float_path),
                 "int8": str(int8_path), "stixels": "UonConfig defaults"}
    for (name, v), t in tallies.items():
        s = t.summary()
        px = t.pixel.summary()
        out[f"{name}_{v}"] = {"ap": px["ap"], "fpr_at_95_tpr": px["fpr_at_95_tpr"],
                              "detection_rate": s["detection_rate"], "fp_per_frame": s["fp_per_frame"],
                              "iou_free_space": s["iou_free_space"]}
    for v in views:
        out[f"max_abs_diff_p_obstacle_{v}"] = {"median": float(np.median(diff[v])), "max": float(np.max(diff[v]))}
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default=FLOAT_MODEL, help="the float model")
    p.add_argument("--out", default=INT8_MODEL, help="the int8 model to write (with --compare: to measure)")
    p.add_argument("--calib", default=None, help="Lost and Found style folder of held-out training frames")
    p.add_argument("--split", default="train", help="split of --calib (never test)")
    p.add_argument("--frames", type=int, default=16, help="calibration frames (the first N of the split)")
    p.add_argument("--format", choices=("qdq", "qoperator"), default="qdq")
    p.add_argument("--per-channel", action="store_true", help="one weight scale per output channel")
    p.add_argument("--method", choices=("minmax", "entropy", "percentile"), default="percentile",
                   help="activation ranges (entropy and percentile need inputs of one size: --views full)")
    p.add_argument("--ops", default=",".join(DEFAULT_OPS), help="op types to quantise, comma separated")
    p.add_argument("--views", default="full", help="views whose network inputs calibrate (with "
                                                          "--compare: the views measured)")
    p.add_argument("--reduce-range", action="store_true", help="7-bit weights (AVX2 without VNNI saturation)")
    p.add_argument("--dynamic", action="store_true", help="dynamic quantisation (no calibration)")
    p.add_argument("--compare", metavar="DATA", default=None,
                   help="instead of writing: figures of --model and --out on DATA (test split by default)")
    p.add_argument("--compare-split", default="test")
    p.add_argument("--limit", type=int, default=None, help="first N frames of DATA (--compare)")
    p.add_argument("--threads", type=int, default=1, help="onnxruntime threads (--compare)")


def run(a: argparse.Namespace) -> int:
    if a.compare:
        res = compare(a.model, a.out, a.compare, a.compare_split, a.limit, tuple(a.views.split(",")), a.threads)
        res["load_avg"] = [round(x, 2) for x in os.getloadavg()]
    else:
        res = quantize(a.model, a.out, a.calib, a.split, a.frames, a.format, a.per_channel, a.method,
                       tuple(a.ops.split(",")), a.dynamic, a.reduce_range, tuple(a.views.split(",")))
    json.dump(res, sys.stdout, indent=1)
    print()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
