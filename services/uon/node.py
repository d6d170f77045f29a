"""The uon process: heat maps and UON stixels from the left image (disparity for 3-D).

A frame -> heat map step -> uon.heatmap (at once) -> joined with the frame's stereo.disparity for
at most ``disparity_wait_ms`` -> stixel step -> uon.stixels (with distance; without it, and marked
degraded, when the disparity does not come in time).

Paced on stereo (``pace="stereo"``, the default) the frames are those stereo matches
(``stereo.frame``, published as stereo starts each): the heat map is computed while SGM runs, and
under overload UON works on exactly the frames stereo and FPHT work on, so the fusion gets whole
frames. Paced on the camera (``camera.stereo``) the newest camera frame wins whenever UON is free.
The pace is read when the process starts (it chooses the subscription).

Changing ``model_path`` (or providers, threads) swaps the model after
:func:`services.uon.step.load_model` accepted the new one; a bad file keeps the old.
"""

from __future__ import annotations

from proto import messages as m
from services.common.join import ClosedFrame, FrameJoin
from services.common.runtime import Input, Service
from services.uon import stixels, verify
from services.uon.config import UonConfig
from services.uon.step import UonStep, load_model

_MODEL_FIELDS = ("model_path", "providers", "intra_op_threads", "inter_op_threads")
_PARTS = ("heat", "disparity")
FRAME_STREAMS = {"stereo": "stereo.frame", "camera": "camera.stereo"}  # pace -> the frames UON works on


class UonNode(Service):
    name = "uon"
    config_model = UonConfig

    @property
    def inputs(self) -> list[Input]:  # type: ignore[override]  # chosen by the pace at start
        # stereo bounds the frames in flight, so its frames queue (none is skipped here); the
        # camera's are newest-wins
        depth = 4 if self.config.pace == "stereo" else 1
        return [Input(FRAME_STREAMS[self.config.pace], depth=depth), Input("stereo.disparity", depth=4)]

    def setup(self) -> None:
        self.frames = FRAME_STREAMS[self.config.pace]
        self.step = UonStep(self.config)
        stixels.warm_up()  # compile before the first frame, not on it
        verify.warm_up()
        self.join = FrameJoin(_PARTS, self.config.disparity_wait_ms / 1e3, self.config.cache_frames)
        self.swaps = 0
        self.unpaired = 0  # heat maps published without their disparity

    def on_config(self, new: UonConfig) -> None:
        if new.pace != self.config.pace:
            raise ValueError("pace chooses the process's subscription: it takes effect at the next start")
        model = self.step.model
        if any(getattr(new, f) != getattr(self.config, f) for f in _MODEL_FIELDS):
            model = load_model(new)  # ModelLoadError (a ValueError) names the file and why; the old model stays
            self.swaps += 1
        failed, unplaced = self.step.failed_check, self.step.unplaced
        self.step = UonStep(new, model)
        self.step.failed_check, self.step.unplaced = failed, unplaced
        self.join.deadline_s = new.disparity_wait_ms / 1e3
        self.join.max_pending = new.cache_frames

    def handle(self, stream: str, msg) -> None:
        key = (msg.header.source, msg.header.frame_id)
        if stream == self.frames:
            if self.config.pace == "camera" and self.queued(stream):
                self.drop(msg.header, f"skipped: a newer message arrived on {stream}")
                return
            heat = self.step.heatmap(msg)
            if self.config.publish_heatmap:
                self.publish("uon.heatmap", heat.message)
            closed = self.join.add("heat", key, heat, self.clock())
        else:
            closed = self.join.add("disparity", key, msg, self.clock())
        self._publish(closed)

    def tick(self) -> None:
        self._publish(self.join.expire(self.clock()))

    def _publish(self, closed: list[ClosedFrame]) -> None:
        for frame in closed:
            heat = frame.parts.get("heat")
            if heat is None:
                continue  # a disparity whose frame this node skipped (counted by the queue)
            disp: m.Disparity | None = frame.parts.get("disparity")
            self.unpaired += disp is None
            self.publish("uon.stixels", self.step.stixels(heat, disp))

    def status_extra(self) -> dict:
        step = getattr(self, "step", None)
        return {"model": str(step.model.path) if step else None, "providers": step.model.providers if step else [],
                "model_stale": getattr(step.model, "stale", None) if step else None,  # an int8 copy of an older float model
                "model_swaps": getattr(self, "swaps", 0), "pace": self.config.pace,
                "waiting_for_disparity": len(self.join) if hasattr(self, "join") else 0,
                "without_disparity": getattr(self, "unpaired", 0),
                "stixels_failed_check": step.failed_check if step else 0,
                "stixels_without_disparity": step.unplaced if step else 0}
