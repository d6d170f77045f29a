"""The stereo step: one stereo frame in, its disparity message out (no bus here).

The stereo node publishes what this returns; ``lostcargo eval`` / ``detect`` call the same step
in-process, so the disparity the evaluation sees is the one the bus carries (float16 included).
Inputs wider than the processing width are matched in two bands (sgm.compute_banded): the
message then also carries the far band at input resolution (``far_disparity``, ``far_row0``).
"""

from __future__ import annotations

import time

import numpy as np

from proto import messages as m
from services.stereo.config import StereoConfig
from services.stereo.sgm import Matchers, compute_banded


class StereoStep:
    def __init__(self, cfg: StereoConfig | None = None) -> None:
        self.cfg = cfg or StereoConfig()
        self.matchers = Matchers.of(self.cfg)  # built first: a bad config raises before anything changes

    def __call__(self, frame: m.StereoFrame) -> m.Disparity:
        t0 = time.perf_counter()
        out = compute_banded(frame.left, frame.right, frame.camera, self.cfg, self.matchers)
        wire = np.float16 if self.cfg.wire_float16 else np.float32
        far = None if out.far is None else out.far.astype(wire)
        return m.Disparity(header=frame.header, camera=out.camera, disparity=out.disparity.astype(wire),
                           input_width=frame.camera.width, compute_ms=(time.perf_counter() - t0) * 1e3,
                           far_disparity=far, far_row0=out.far_row0)
