"""The UON steps: a stereo frame in, its heat map out; a heat map and its disparity in, UON stixels
out (no bus here).

The uon node publishes what these return, pairing heat maps with disparities as they arrive;
``lostcargo eval`` / ``detect`` call the same steps in-process with the frame's own disparity.
Stixels are computed from the network's float probabilities; the published heat map is their
uint8 quantisation, which is what the fusion reads on either path.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from proto import messages as m
from services.uon.config import UonConfig, resolve_model_path
from services.uon.inference import UonModel, load_checked, quantise
from services.uon.pipeline import grid_stixel_width, heatmap_probs, uon_stixels_of


@dataclasses.dataclass
class Heat:
    """One frame's network output, kept until its disparity comes."""

    frame: m.StereoFrame
    probs: np.ndarray  # (3, h, w) float32 on the heat map's grid
    message: m.HeatMap  # what is published (quantised)

    @property
    def header(self) -> m.Header:
        return self.frame.header


def load_model(cfg: UonConfig) -> UonModel:
    """The model ``cfg`` names, proven to work on a test input (ModelLoadError names the file and why)."""
    return load_checked(resolve_model_path(cfg.model_path), cfg.providers,
                        (cfg.intra_op_threads, cfg.inter_op_threads), cfg.input_width)


class UonStep:
    def __init__(self, cfg: UonConfig, model: UonModel | None = None) -> None:
        self.cfg = cfg
        self.model = model if model is not None else load_model(cfg)
        self.failed_check = 0  # UON stixels the geometric check dropped (services/uon/verify.py)
        self.unplaced = 0  # UON stixels dropped for want of any valid disparity in their box (require_disparity)

    def heatmap(self, frame: m.StereoFrame) -> Heat:
        t0 = time.perf_counter()
        probs = heatmap_probs(self.model, frame.left, frame.camera, self.cfg)
        ms = (time.perf_counter() - t0) * 1e3
        msg = m.HeatMap(header=frame.header, probs=quantise(probs), input_width=frame.camera.width, compute_ms=ms)
        return Heat(frame, probs, msg)

    def stixels(self, heat: Heat, disp: m.Disparity | None) -> m.StixelFrame:
        """UON stixels in input pixels; without a disparity they carry no distance and are degraded."""
        t0 = time.perf_counter()
        d = None if disp is None else np.asarray(disp.disparity, dtype=np.float32)
        camera = heat.frame.camera
        st = uon_stixels_of(heat.probs, camera, self.cfg, heat.frame.left, heat.frame.right, d,
                            heat.frame.ego_mask)
        self.failed_check += st.failed_check
        self.unplaced += st.unplaced
        cols = st.columns
        sx = camera.width / heat.probs.shape[2]
        missing = [] if disp is not None else ["stereo.disparity"]
        ms = heat.message.compute_ms + (time.perf_counter() - t0) * 1e3
        width = grid_stixel_width(self.cfg, heat.probs.shape[2])
        return m.StixelFrame.from_columns(heat.header, "uon", max(1, int(round(width * sx))), cols,
                                          method="uon", degraded=bool(missing), missing=missing, compute_ms=ms)
