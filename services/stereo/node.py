"""The stereo process: stereo pair in, SGM disparity (processing resolution) out, keyed by frame_id."""

from __future__ import annotations

from proto import messages as m
from services.common.runtime import Input, Service
from services.stereo.config import StereoConfig
from services.stereo.step import StereoStep


class StereoNode(Service):
    name = "stereo"
    config_model = StereoConfig
    inputs = [Input("camera.stereo")]

    def setup(self) -> None:
        self.step = StereoStep(self.config)

    def on_config(self, new: StereoConfig) -> None:
        self.step = StereoStep(new)  # builds first: a failure leaves the old matcher running

    def handle(self, stream: str, msg: m.StereoFrame) -> None:
        self.publish("stereo.disparity", self.step(msg))
