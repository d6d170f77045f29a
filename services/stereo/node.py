"""The stereo process: stereo pair in, SGM disparity (processing resolution) out, keyed by frame_id."""

from __future__ import annotations

import time

import numpy as np

from proto import messages as m
from services.common.runtime import Input, Service
from services.stereo.config import StereoConfig
from services.stereo.sgm import compute_disparity, make_matcher


class StereoNode(Service):
    name = "stereo"
    config_model = StereoConfig
    inputs = [Input("camera.stereo")]

    def setup(self) -> None:
        self.matcher = make_matcher(self.config)

    def on_config(self, new: StereoConfig) -> None:
        self.matcher = make_matcher(new)  # builds first: a failure leaves the old matcher running

    def handle(self, stream: str, msg: m.StereoFrame) -> None:
        t0 = time.perf_counter()
        disp, cam = compute_disparity(msg.left, msg.right, msg.camera, self.config, self.matcher)
        if self.config.wire_float16:
            disp = disp.astype(np.float16)
        self.publish("stereo.disparity", m.Disparity(
            header=msg.header, camera=cam, disparity=disp, input_width=msg.camera.width,
            compute_ms=(time.perf_counter() - t0) * 1e3))
