"""The uon process: heat maps and UON stixels from the left image (disparity for 3-D).

Paced on stereo (``pace="stereo"``, the default): a camera frame waits for its stereo.disparity, then
heat map step -> uon.heatmap -> stixel step -> uon.stixels. Stereo matches frames in order, so a
disparity for frame n means stereo skipped the waiting frames before n: they are given up with that
reason. UON thus works on exactly the frames stereo (and FPHT, which also waits for them) works on,
and under overload the fusion gets whole frames instead of a UON part of one frame and a stereo
part of another. Without disparities for ``stereo_silent_s`` UON paces itself on the camera.

Paced on the camera: camera.stereo -> heat map step -> uon.heatmap (at once) -> joined with the
frame's stereo.disparity for at most ``disparity_wait_ms`` -> stixel step -> uon.stixels (with
distance; without it, and marked degraded, when the disparity does not come in time). Changing ``model_path`` (or providers,
threads) swaps the model after :func:`services.uon.step.load_model` accepted the new one; a bad
file keeps the old.
"""

from __future__ import annotations

import collections

from proto import messages as m
from services.common.join import ClosedFrame, FrameJoin
from services.common.runtime import Input, Service
from services.uon.config import UonConfig
from services.uon.step import UonStep, load_model

_MODEL_FIELDS = ("model_path", "providers", "intra_op_threads", "inter_op_threads")
_PARTS = ("heat", "disparity")


class UonNode(Service):
    name = "uon"
    config_model = UonConfig
    # camera frames queue (paced on stereo they only wait, so a frame arriving while a heat map is
    # computed must not push out the one stereo is matching); paced on the camera the newest wins
    inputs = [Input("camera.stereo", depth=3), Input("stereo.disparity", depth=4)]

    def setup(self) -> None:
        self.step = UonStep(self.config)
        self.join = FrameJoin(_PARTS, self.config.disparity_wait_ms / 1e3, self.config.cache_frames)
        self.swaps = 0
        self.unpaired = 0  # heat maps published without their disparity
        self.waiting: collections.OrderedDict = collections.OrderedDict()  # camera frames awaiting a disparity
        self.last_disparity = self.clock()  # stereo gets stereo_silent_s from the start to speak
        self.stereo_skipped = 0

    def on_config(self, new: UonConfig) -> None:
        model = self.step.model
        if any(getattr(new, f) != getattr(self.config, f) for f in _MODEL_FIELDS):
            model = load_model(new)  # ModelLoadError (a ValueError) names the file and why; the old model stays
            self.swaps += 1
        self.step = UonStep(new, model)
        self.join.deadline_s = new.disparity_wait_ms / 1e3
        self.join.max_pending = new.cache_frames

    def handle(self, stream: str, msg) -> None:
        key = (msg.header.source, msg.header.frame_id)
        if stream == "camera.stereo":
            if self._paced_on_stereo():
                self._wait_for_disparity(key, msg)
                return
            if self.queued("camera.stereo"):
                self.drop(msg.header, "skipped: a newer message arrived on camera.stereo")
                return
            closed = self.join.add("heat", key, self._heatmap(msg), self.clock())
        else:
            self.last_disparity = self.clock()
            frame = self._take_waiting(key)
            if frame is not None:
                self.publish("uon.stixels", self.step.stixels(self._heatmap(frame), msg))
                return
            closed = self.join.add("disparity", key, msg, self.clock())
        self._publish(closed)

    def tick(self) -> None:
        if self.waiting and not self._paced_on_stereo():
            # stereo fell silent: the newest waiting frame goes on without its disparity
            key, frame = self.waiting.popitem(last=True)
            self._give_up_waiting(f"skipped: no disparity for {self.config.stereo_silent_s:g} s, uon paces "
                                  "on the camera")
            self._publish(self.join.add("heat", key, self._heatmap(frame), self.clock()))
        self._publish(self.join.expire(self.clock()))

    def _paced_on_stereo(self) -> bool:
        return self.config.pace == "stereo" and self.clock() - self.last_disparity < self.config.stereo_silent_s

    def _heatmap(self, frame: m.StereoFrame):
        heat = self.step.heatmap(frame)
        if self.config.publish_heatmap:
            self.publish("uon.heatmap", heat.message)
        return heat

    def _wait_for_disparity(self, key, frame: m.StereoFrame) -> None:
        self.waiting[key] = frame
        while len(self.waiting) > self.config.cache_frames:
            _, old = self.waiting.popitem(last=False)
            self.drop(old.header, f"skipped: no disparity while {self.config.cache_frames} newer frames came")

    def _take_waiting(self, key) -> m.StereoFrame | None:
        """The frame of this disparity; the waiting frames with lower frame ids stereo skipped (the
        camera numbers its frames in order; ``source`` names the image, not the camera)."""
        frame = self.waiting.pop(key, None)
        for k in [k for k in self.waiting if k[1] < key[1]]:
            self.stereo_skipped += 1
            self.drop(self.waiting.pop(k).header, "skipped: stereo skipped this frame (uon paces on stereo)")
        return frame

    def _give_up_waiting(self, reason: str) -> None:
        while self.waiting:
            _, old = self.waiting.popitem(last=False)
            self.drop(old.header, reason)

    def _publish(self, closed: list[ClosedFrame]) -> None:
        for frame in closed:
            heat = frame.parts.get("heat")
            if heat is None:
                continue  # a disparity whose camera frame this node skipped (counted by the queue)
            disp: m.Disparity | None = frame.parts.get("disparity")
            self.unpaired += disp is None
            self.publish("uon.stixels", self.step.stixels(heat, disp))

    def status_extra(self) -> dict:
        step = getattr(self, "step", None)
        return {"model": str(step.model.path) if step else None, "providers": step.model.providers if step else [],
                "model_swaps": getattr(self, "swaps", 0),
                "waiting_for_disparity": len(self.join) + len(self.waiting) if hasattr(self, "join") else 0,
                "stereo_skipped": getattr(self, "stereo_skipped", 0),
                "without_disparity": getattr(self, "unpaired", 0)}
