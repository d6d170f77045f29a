"""The fusion process: joins disparity, heat map, UON and FPHT stixels by frame and publishes the
probabilistic fusion (``fusion.stixels``, method "prob", stixels above ``p_thresh``); with a driving
corridor configured, the stixels above ``p_thresh`` off it go to ``fusion.off_corridor``.

Camera frames open a frame too, so every camera frame ends as one fused frame (degraded, with the
missing inputs named, when some did not arrive before the deadline) or one drop record. The node
learns of them from ``camera.frame`` (header and rig, a few hundred bytes), never the pixels. A
frame stereo skips (its drop record says so and why) is forgotten at once unless a detector's part
of it has already come: it neither waits for the deadline nor pushes frames in flight out of the
join when the camera is far faster than the pipeline.
"""

from __future__ import annotations

import time
from typing import Any

from proto import messages as m
from services.common.runtime import Input, Service
from services.fusion.config import FusionConfig, corridor_enabled
from services.fusion.frame import CAMERA_PART, PARTS, STREAM_TO_PART, NothingToFuse, fuse, header_of
from services.common.join import ClosedFrame, FrameJoin

CAMERA_STREAM = "camera.frame"  # that a frame exists; the fusion never reads pixels
DETECTOR_PARTS = ("heatmap", "uon", "fpht")  # a frame holding one of these is fused, whatever stereo did
# queues deep enough that a short stall does not lose a frame's part (a loss is counted as skipped)
_DEPTH = 8


class FusionNode(Service):
    name = "fusion"
    config_model = FusionConfig
    inputs = [Input(CAMERA_STREAM, depth=_DEPTH)] + [Input(s, depth=_DEPTH) for s in PARTS.values()] + \
        [Input("dropped", depth=_DEPTH, parts={"stage": "stereo"})]

    def setup(self) -> None:
        self.join = self._make_join(self.config)
        self.outcomes = {"complete": 0, "degraded": 0, "dropped": 0, "skipped_by_stereo": 0}
        self.tentative_reported = 0  # reported stixels taken from FPHT's tentative tier (with UON's support)

    @staticmethod
    def _make_join(cfg: FusionConfig) -> FrameJoin:
        return FrameJoin(tuple(PARTS), cfg.deadline_ms / 1e3, cfg.max_pending_frames, optional=(CAMERA_PART,))

    def on_config(self, new: FusionConfig) -> None:
        # the join's timing changes take effect for frames opened from now on
        self.join.deadline_s = new.deadline_ms / 1e3
        self.join.max_pending = new.max_pending_frames

    def handle(self, stream: str, msg: Any) -> None:
        frame_key = (msg.header.source, msg.header.frame_id)
        if stream == "dropped":  # stereo has given this frame its outcome
            self.outcomes["skipped_by_stereo"] += self.join.discard(frame_key, unless=DETECTOR_PARTS)
            return
        part = CAMERA_PART if stream == CAMERA_STREAM else STREAM_TO_PART[stream]
        for closed in self.join.add(part, frame_key, msg, self.clock()):
            self._emit(closed)

    def tick(self) -> None:
        for closed in self.join.expire(self.clock()):
            self._emit(closed)

    def teardown(self) -> None:
        if hasattr(self, "join"):
            for closed in self.join.flush():
                try:
                    self._emit(closed)
                except Exception:  # noqa: BLE001 - the session may be closing
                    pass

    def _emit(self, closed: ClosedFrame) -> None:
        t0 = time.perf_counter()
        try:
            fused = fuse(closed.parts, closed.missing, self.config)
        except NothingToFuse as exc:
            self.outcomes["dropped"] += 1
            self.drop(header_of(closed.parts), str(exc))
            return
        out = fused.message
        out.compute_ms = (time.perf_counter() - t0) * 1e3
        self.outcomes["degraded" if out.degraded else "complete"] += 1
        self.tentative_reported += int(out.tentative.sum())
        self.publish("fusion.stixels", out)
        if corridor_enabled(self.config):
            # what the corridor keeps out of the lane is reported, never silently dropped
            self.publish("fusion.off_corridor", m.StixelFrame.from_columns(
                out.header, "fusion", out.stixel_width, fused.off_corridor, method="off-corridor",
                degraded=out.degraded, missing=list(out.missing)))

    def status_extra(self) -> dict[str, Any]:
        return {"frames": dict(getattr(self, "outcomes", {})), "pending": len(getattr(self, "join", ())),
                "late_parts": getattr(getattr(self, "join", None), "late", 0),
                "stixels_from_tentative": getattr(self, "tentative_reported", 0)}
