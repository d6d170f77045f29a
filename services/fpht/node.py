"""The fpht process: stereo frame + its disparity in, FPHT stixels (input pixels) out.

The frames are those stereo matches (``stereo.frame``), so FPHT skips no frame of its own: stereo
paces the pipeline (services/stereo/node.py).

The two inputs arrive separately and are joined by (source, frame_id) in the services' one
pairing helper; a frame whose partner does not come within ``PAIR_WAIT_S`` (or that is pushed
out by newer frames) is given up with a FrameDropped record naming what was missing.
"""

from __future__ import annotations

from services.common.join import ClosedFrame, FrameJoin
from services.common.runtime import Input, Service
from services.fpht import kernels
from services.fpht.config import FphtConfig
from services.fpht.step import fpht_step, grey_only

KEEP_FRAMES = 8  # frames (or early disparities) held while waiting for their partner
PAIR_WAIT_S = 2.0  # far longer than SGM takes: a partner later than this was skipped upstream
_PARTS = ("frame", "disparity")


class FphtNode(Service):
    name = "fpht"
    config_model = FphtConfig
    # frames are held a little longer than a disparity takes to be computed
    inputs = [Input("stereo.frame", depth=4), Input("stereo.disparity", depth=4)]

    def setup(self) -> None:
        self.join = FrameJoin(_PARTS, PAIR_WAIT_S, KEEP_FRAMES)
        self.grey_only_frames = 0  # chroma wanted, but the camera sent a grey image (its right_grey)
        kernels.warm_up()  # compile before the first frame, not on it

    def on_config(self, new: FphtConfig) -> None:
        """Every FphtConfig is usable as validated; the next frame runs with it."""

    def handle(self, stream: str, msg) -> None:
        part = "frame" if stream == "stereo.frame" else "disparity"
        self._process(self.join.add(part, (msg.header.source, msg.header.frame_id), msg, self.clock()))

    def tick(self) -> None:
        self._process(self.join.expire(self.clock()))

    def _process(self, closed: list[ClosedFrame]) -> None:
        for c in closed:
            if c.complete:
                self.grey_only_frames += grey_only(c.parts["frame"], c.parts["disparity"], self.config)
                self.publish("fpht.stixels", fpht_step(c.parts["frame"], c.parts["disparity"], self.config))
                continue
            have = next(iter(c.parts.values()))
            why = "disparity never arrived" if "frame" in c.parts else "stereo frame for this disparity never arrived"
            self.drop(have.header, f"{why} ({c.reason})")

    def status_extra(self) -> dict:
        join = getattr(self, "join", None)
        return {"held_frames": len(join) if join else 0, "late_parts": join.late if join else 0,
                "grey_only_frames": getattr(self, "grey_only_frames", 0)}
