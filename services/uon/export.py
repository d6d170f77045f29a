"""ONNX export of a UON network (softmax inside, dynamic batch, height and width).

The exported graph has one input ``image`` (N, 3, H, W) float32 RGB 0..255 and one output
``probs`` (N, 3, H, W) float32 class probabilities in UON_CLASSES order. Metadata properties
record the architecture and training facts so a model file describes itself.
"""

from __future__ import annotations

import json
import pathlib
import tempfile
import warnings

import numpy as np
import torch

from services.uon.nets import WithSoftmax

INPUT_NAME = "image"
OUTPUT_NAME = "probs"
OPSET = 17


def export_onnx(net: torch.nn.Module, path: str | pathlib.Path, *, metadata: dict | None = None,
                sample_hw: tuple[int, int] = (128, 256)) -> pathlib.Path:
    """Write ``net`` (logits) as an ONNX file with the softmax appended; returns the path.

    The file is written beside its target and renamed into place, so a running process that
    hot-swaps models never sees a half-written file.
    """
    import onnx

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = WithSoftmax(net).eval().cpu()
    dummy = torch.zeros(1, 3, *sample_hw)
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        tmp_path = pathlib.Path(tmp) / path.name
        # the TorchScript exporter: the torch.export-based one needs onnxscript, which we do not ship
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(
                model, (dummy,), str(tmp_path), dynamo=False, opset_version=OPSET,
                input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                dynamic_axes={INPUT_NAME: {0: "n", 2: "h", 3: "w"}, OUTPUT_NAME: {0: "n", 2: "h", 3: "w"}},
                do_constant_folding=True,
            )
        proto = onnx.load(str(tmp_path))
        meta = {"producer": "lostcargo", "classes": "free_space,obstacle,background", **(metadata or {})}
        for k, v in meta.items():
            entry = proto.metadata_props.add()
            entry.key = str(k)
            entry.value = v if isinstance(v, str) else json.dumps(v)
        onnx.checker.check_model(proto)
        onnx.save(proto, str(tmp_path))
        tmp_path.replace(path)
    return path


def parity(net: torch.nn.Module, path: str | pathlib.Path, hw: tuple[int, int] = (96, 160), seed: int = 0) -> float:
    """Max abs difference of torch and onnxruntime probabilities on a random image."""
    import onnxruntime as ort

    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 255, size=(1, 3, *hw)).astype(np.float32)
    with torch.no_grad():
        ref = WithSoftmax(net).eval()(torch.from_numpy(x)).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run([OUTPUT_NAME], {INPUT_NAME: x})[0]
    return float(np.abs(ref - got).max())
