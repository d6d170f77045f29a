"""The uon process: heat maps and UON stixels from the left image (disparity for 3-D).

camera.stereo -> network -> uon.heatmap (at once) -> waits up to ``disparity_wait_ms`` for the
frame's stereo.disparity -> uon.stixels (with distance; without it, and marked degraded, when the
disparity does not come in time). Changing ``model_path`` (or providers, threads) swaps the model
after :func:`services.uon.inference.load_checked` accepted the new one; a bad file keeps the old.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from proto import messages as m
from services.common.runtime import Input, Service
from services.uon.config import UonConfig, resolve_model_path
from services.uon.inference import load_checked, quantise
from services.uon.pending import PendingPairs
from services.uon.pipeline import stixels_from_probs

_MODEL_FIELDS = ("model_path", "providers", "intra_op_threads", "inter_op_threads")


@dataclasses.dataclass
class _Heat:
    header: m.Header
    camera: m.CameraModel  # at the input image's size
    probs: np.ndarray  # (3, h, w) float32 at processing size
    infer_ms: float


def _load(cfg: UonConfig):
    return load_checked(resolve_model_path(cfg.model_path), cfg.providers,
                        (cfg.intra_op_threads, cfg.inter_op_threads), cfg.input_width)


class UonNode(Service):
    name = "uon"
    config_model = UonConfig
    inputs = [Input("camera.stereo", depth=1), Input("stereo.disparity", depth=4)]

    def setup(self) -> None:
        self.model = _load(self.config)
        self.pending = PendingPairs(self.config.disparity_wait_ms / 1e3, self.config.cache_frames)
        self.swaps = 0

    def on_config(self, new: UonConfig) -> None:
        if any(getattr(new, f) != getattr(self.config, f) for f in _MODEL_FIELDS):
            model = _load(new)  # ModelLoadError (a ValueError) names the file and why; the old model stays
            self.model = model
            self.swaps += 1
        self.pending.wait_s = new.disparity_wait_ms / 1e3
        self.pending.capacity = new.cache_frames

    def handle(self, stream: str, msg) -> None:
        now = time.monotonic()
        if stream == "camera.stereo":
            t0 = time.perf_counter()
            probs = self.model.predict(msg.left, self.config.input_width)
            infer_ms = (time.perf_counter() - t0) * 1e3
            if self.config.publish_heatmap:
                self.publish("uon.heatmap", m.HeatMap(header=msg.header, probs=quantise(probs),
                                                      input_width=msg.camera.width, compute_ms=infer_ms))
            heat = _Heat(msg.header, msg.camera, probs, infer_ms)
            done = self.pending.add_heatmap(_key(msg.header), heat, now)
        else:
            done = self.pending.add_disparity(_key(msg.header), msg, now)
        for _, heat, disp in done:
            self._publish_stixels(heat, disp)

    def tick(self) -> None:
        for _, heat, disp in self.pending.expire(time.monotonic()):
            self._publish_stixels(heat, disp)

    def _publish_stixels(self, heat: _Heat, disp: m.Disparity | None) -> None:
        t0 = time.perf_counter()
        d = None if disp is None else np.asarray(disp.disparity, dtype=np.float32)
        cols, _ = stixels_from_probs(heat.probs, heat.camera, self.config, d)
        sx = heat.camera.width / heat.probs.shape[2]
        ms = heat.infer_ms + (time.perf_counter() - t0) * 1e3
        missing = [] if disp is not None else ["stereo.disparity"]
        frame = m.StixelFrame.from_columns(heat.header, "uon", max(1, int(round(self.config.stixel_width * sx))),
                                           cols, method="uon", degraded=bool(missing), missing=missing,
                                           compute_ms=ms)
        self.publish("uon.stixels", frame)

    def status_extra(self) -> dict:
        model = getattr(self, "model", None)
        return {"model": str(model.path) if model else None, "providers": model.providers if model else [],
                "model_swaps": getattr(self, "swaps", 0),
                "waiting_for_disparity": len(self.pending) if hasattr(self, "pending") else 0,
                "without_disparity": self.pending.unpaired if hasattr(self, "pending") else 0}


def _key(header: m.Header) -> tuple[str, int]:
    return header.source, header.frame_id
