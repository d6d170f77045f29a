"""onnxruntime inference of the UON network.

:class:`UonModel` runs an exported model (input ``image`` (N, 3, H, W) float32 RGB 0..255, output
``probs`` (N, 3, H, W) in UON_CLASSES order). :meth:`UonModel.predict` returns probabilities at
the *processing size*: the image resized to ``input_width`` (aspect kept), or the image's own size
when ``input_width`` is None. :func:`probs_at` resizes a heat map to any grid (e.g. the disparity's)
so fusion can read both on one grid. :func:`load_checked` validates a candidate model file before
a hot swap.
"""

from __future__ import annotations

import hashlib
import json
import logging
import pathlib
from typing import Sequence

import cv2
import numpy as np

from services.uon.data import to_rgb8

INPUT_NAME = "image"
OUTPUT_NAME = "probs"
# metadata of a quantised model (services.uon.quantize): the float model's file name and its bytes' sha256
SOURCE_KEY, SOURCE_SHA_KEY = "quantised_from", "quantised_from_sha256"

log = logging.getLogger(__name__)


def file_sha256(path: str | pathlib.Path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def stale_quantisation(path: str | pathlib.Path, metadata: dict) -> str | None:
    """Why a quantised model no longer matches the float model it was made from, or None.

    A retrained float model beside its int8 copy leaves the copy running the old weights: the
    copy records the float file's name and sha256, and the file of that name beside it must still
    have those bytes. Models without the record (float models, older copies) give None."""
    name, sha = metadata.get(SOURCE_KEY), metadata.get(SOURCE_SHA_KEY)
    if not name or not sha:
        return None
    src = pathlib.Path(path).with_name(str(name))
    if not src.is_file():
        return None  # the int8 file travels alone (a Docker image): nothing to compare with
    if file_sha256(src) != sha:
        return (f"UON model {path} was quantised from an earlier {src}: it runs the old weights; "
                f"run `lostcargo quantize` again")
    return None


class ModelLoadError(ValueError):
    """A model file that cannot be used; the message names the file and the reason."""


def processing_shape(image_hw: tuple[int, int], input_width: int | None) -> tuple[int, int]:
    """(h, w) the network sees for an image of ``image_hw`` at ``input_width`` (aspect kept)."""
    h, w = image_hw
    if not input_width or input_width == w:
        return h, w
    return max(1, int(round(h * input_width / w))), int(input_width)


def probs_at(probs: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(3, h, w) probabilities (float or uint8) -> (3, H, W) at ``shape`` by bilinear resizing.

    Bilinear interpolation of probabilities keeps them summing to one.
    """
    probs = np.asarray(probs)
    if probs.ndim != 3 or probs.shape[0] != 3:
        raise ValueError(f"probs must be (3, H, W), got {probs.shape}")
    if probs.shape[1:] == tuple(shape):
        return probs
    # plane by plane: the planes are contiguous already, and a (H, W, 3) copy and back took 95 % of
    # the time (2048×1024 uint8 → 1024×512: 21 → 0.8 ms; the same values)
    size = (int(shape[1]), int(shape[0]))
    return np.stack([cv2.resize(np.ascontiguousarray(c), size, interpolation=cv2.INTER_LINEAR) for c in probs])


def quantise(probs: np.ndarray) -> np.ndarray:
    """(3, H, W) float probabilities -> uint8 p·255 rounded to nearest (the HeatMap wire format).

    One OpenCV pass (saturating |255·p|, 6.6× faster than the numpy round-clip-cast on a
    2048×1024 heat map: 1.8 vs 12.0 ms); probabilities are never negative, so the absolute value
    changes nothing.
    """
    p = np.ascontiguousarray(probs, dtype=np.float32)
    return cv2.convertScaleAbs(p.reshape(-1, p.shape[-1]), alpha=255.0).reshape(p.shape)


def dequantise(probs_u8: np.ndarray) -> np.ndarray:
    return np.asarray(probs_u8, dtype=np.float32) / 255.0


def _threads(threads: int | Sequence[int] | None) -> tuple[int, int]:
    if threads is None:
        return 0, 0
    if isinstance(threads, int):
        return threads, 1
    intra, inter = threads
    return int(intra), int(inter)


class UonModel:
    """An ONNX UON model in an onnxruntime session.

    Args:
        path: the .onnx file.
        providers: execution providers in order of preference; unavailable ones are skipped
            (None = CUDA, then CPU).
        threads: intra-op thread count, or (intra, inter); 0 = onnxruntime's default.
        input_width: processing width of :meth:`predict` (None = the image's own width).
    """

    def __init__(self, path: str | pathlib.Path, providers: Sequence[str] | None = None,
                 threads: int | Sequence[int] | None = None, input_width: int | None = None):
        import onnxruntime as ort

        from services.uon.config import KNOWN_PROVIDERS, available_providers

        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise ModelLoadError(f"UON model {self.path} does not exist or is not a file")
        try:
            wanted = available_providers(list(providers or KNOWN_PROVIDERS))
        except ValueError as exc:
            raise ModelLoadError(f"UON model {self.path}: {exc}") from None
        so = ort.SessionOptions()
        so.intra_op_num_threads, so.inter_op_num_threads = _threads(threads)
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self.session = ort.InferenceSession(str(self.path), so, providers=wanted)
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ModelLoadError(f"UON model {self.path} cannot be loaded: {exc}") from None
        inputs = [i.name for i in self.session.get_inputs()]
        outputs = [o.name for o in self.session.get_outputs()]
        if inputs != [INPUT_NAME] or outputs != [OUTPUT_NAME]:
            raise ModelLoadError(f"UON model {self.path} has inputs {inputs} and outputs {outputs}, "
                                 f"expected [{INPUT_NAME!r}] and [{OUTPUT_NAME!r}]")
        self.providers = self.session.get_providers()
        meta = self.session.get_modelmeta().custom_metadata_map
        self.metadata = {k: _maybe_json(v) for k, v in meta.items()}
        self.input_width = input_width
        self.stale = stale_quantisation(self.path, meta)  # the reason, or None
        if self.stale:
            log.warning(self.stale)

    def run(self, batch: np.ndarray) -> np.ndarray:
        """(N, 3, H, W) float32 0..255 -> (N, 3, H, W) float32 probabilities."""
        return self.session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(batch, dtype=np.float32)})[0]

    def predict(self, image: np.ndarray, input_width: int | None = None) -> np.ndarray:
        """Left image (H, W, 3) RGB (or (H, W) grey; uint8 or uint16) -> (3, h, w) float32 probabilities
        at the processing size (``input_width`` here, else the model's, else the image's own width)."""
        img = to_rgb8(image)
        width = input_width or self.input_width
        h, w = processing_shape(img.shape[:2], width)
        if (h, w) != img.shape[:2]:
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if w < img.shape[1] else cv2.INTER_LINEAR)
        x = img.transpose(2, 0, 1)[None].astype(np.float32)
        return self.run(x)[0]

    def __repr__(self) -> str:
        return f"UonModel({str(self.path)!r}, providers={self.providers})"


def _maybe_json(v: str):
    try:
        return json.loads(v)
    except (TypeError, ValueError):
        return v


def load_checked(path: str | pathlib.Path, providers: Sequence[str] | None = None,
                 threads: int | Sequence[int] | None = None, input_width: int | None = None) -> UonModel:
    """Load a candidate model and prove it works: a tiny odd-sized input must give three channels
    of finite probabilities summing to one at the input's size. Raises :class:`ModelLoadError`."""
    model = UonModel(path, providers, threads, input_width)
    x = np.random.default_rng(0).uniform(0, 255, size=(1, 3, 40, 72)).astype(np.float32)
    try:
        y = model.run(x)
    except Exception as exc:  # noqa: BLE001 - any runtime failure disqualifies the file
        raise ModelLoadError(f"UON model {model.path} fails on a 72x40 test image: {exc}") from None
    if y.shape != (1, 3, 40, 72):
        raise ModelLoadError(f"UON model {model.path} outputs shape {y.shape} for a (1, 3, 40, 72) input; "
                             "expected (1, 3, 40, 72) class probabilities")
    if not np.isfinite(y).all():
        raise ModelLoadError(f"UON model {model.path} outputs non-finite values")
    sums = y.sum(axis=1)
    if np.abs(sums - 1).max() > 1e-3 or y.min() < -1e-6:
        raise ModelLoadError(f"UON model {model.path} outputs are not probabilities (channel sums "
                             f"{sums.min():.3f}..{sums.max():.3f}); is the softmax missing?")
    return model
