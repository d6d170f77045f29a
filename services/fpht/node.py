"""The fpht process: stereo frame + its disparity in, FPHT stixels (input pixels) out.

The two inputs arrive separately; recent stereo frames wait in a small table keyed by
(source, frame_id) until their disparity comes (and a disparity that overtakes its frame waits
for it). A disparity whose frame is gone is given up with a FrameDropped record.
"""

from __future__ import annotations

import collections
import time

from proto import messages as m
from services.common.runtime import Input, Service
from services.common.stixels import scale_columns
from services.fpht.config import FphtConfig
from services.fpht.detector import detect

KEEP_FRAMES = 8  # stereo frames (and early disparities) held while waiting for their partner


def _key(header: m.Header) -> tuple[str, int]:
    return header.source, header.frame_id


class FphtNode(Service):
    name = "fpht"
    config_model = FphtConfig
    # frames are held a little longer than a disparity takes to be computed
    inputs = [Input("camera.stereo", depth=4), Input("stereo.disparity", depth=2)]

    def setup(self) -> None:
        self.frames: collections.OrderedDict[tuple[str, int], m.StereoFrame] = collections.OrderedDict()
        self.early: collections.OrderedDict[tuple[str, int], m.Disparity] = collections.OrderedDict()
        self.newest_frame_id = -1

    def on_config(self, new: FphtConfig) -> None:
        """Every FphtConfig is usable as validated; the next frame runs with it."""

    def handle(self, stream: str, msg) -> None:
        if stream == "camera.stereo":
            key = _key(msg.header)
            disp = self.early.pop(key, None)
            if disp is not None:
                self.process(msg, disp)
                return
            self.frames[key] = msg
            self.newest_frame_id = max(self.newest_frame_id, msg.header.frame_id)
            while len(self.frames) > KEEP_FRAMES:
                self.frames.popitem(last=False)
            return
        key = _key(msg.header)
        frame = self.frames.pop(key, None)
        if frame is not None:
            self.process(frame, msg)
        elif msg.header.frame_id > self.newest_frame_id:
            self.early[key] = msg  # the disparity overtook its stereo frame
            while len(self.early) > KEEP_FRAMES:
                _, old = self.early.popitem(last=False)
                self.drop(old.header, "stereo frame never arrived")
        else:
            self.drop(msg.header, "stereo frame for this disparity is no longer held (skipped or too old)")

    def process(self, frame: m.StereoFrame, disp: m.Disparity) -> None:
        t0 = time.perf_counter()
        cols = detect(frame.left, frame.right, disp.disparity, disp.camera, self.config)
        sx = frame.camera.width / disp.camera.width
        stixel_width = max(int(round(self.config.stixel_width_px * sx)), 1)
        out = m.StixelFrame.from_columns(frame.header, "fpht", stixel_width, scale_columns(cols, sx),
                                         method="fpht", compute_ms=(time.perf_counter() - t0) * 1e3)
        self.publish("fpht.stixels", out)

    def status_extra(self) -> dict:
        return {"held_frames": len(getattr(self, "frames", {})), "early_disparities": len(getattr(self, "early", {}))}
