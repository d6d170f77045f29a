"""The camera process: publishes stereo frames from a source at a fixed rate with increasing frame_ids."""

from __future__ import annotations

import argparse
import time

from proto import messages as m
from services.camera.config import CameraConfig, ego_mask_array
from services.camera.sources import info_message, open_source, stereo_message, truth_message
from services.common.ego import cells_from_mask
from services.common.runtime import Service


# options that apply from the next frame on; any other change opens the source again
_LIVE = {"rate_hz", "loop", "ground_truth"}


class CameraNode(Service):
    name = "camera"
    config_model = CameraConfig
    inputs = []
    idle_wait_s = 0.005  # the camera is driven by its clock, not by inputs

    @staticmethod
    def config_from_flags(args: argparse.Namespace) -> dict:
        out = {}
        if getattr(args, "source", None):
            out["source"] = args.source
        if getattr(args, "rate", None):
            out["rate_hz"] = args.rate
        if getattr(args, "loop", None):
            out["loop"] = True
        return out

    def setup(self) -> None:
        self.source = open_source(self.config)
        # ground truth goes only to subscribers the session knows of: wait for them only when it is on
        waits = ("camera.stereo", "camera.truth") if self.config.ground_truth else ("camera.stereo",)
        self._wait_for_routes(waits, self.config.routes_wait_s)
        self.frame_id = 0
        self.index = 0
        self.next_due = time.monotonic()
        self.finished = False

    def _wait_for_routes(self, names: tuple[str, ...], timeout_s: float) -> None:
        """Declare the publishers of ``names`` now and wait until each reports a subscriber, or
        ``timeout_s`` passes (nobody may be listening: then the camera runs for no one, as before)."""
        deadline = time.monotonic() + timeout_s
        while not all(self.has_subscribers(n) for n in names) and time.monotonic() < deadline:
            time.sleep(0.01)

    def on_config(self, new: CameraConfig) -> None:
        if new.source != self.config.source or new.model_dump(exclude=_LIVE) != self.config.model_dump(exclude=_LIVE):
            source = open_source(new)  # raises when the new source cannot be opened: the old one stays
            self._close_source()
            self.source, self.index = source, 0
        self.next_due = time.monotonic()

    def tick(self) -> None:
        now = time.monotonic()
        if self.finished or now < self.next_due:
            return
        available = self.source.available()
        if available == 0:
            return  # the renderer has not finished its first frame yet
        if self.index >= available:
            if not self.source.done:
                self.index = 0  # loop over what is cached while the rest renders
            elif self.config.loop:
                self.index = 0
            else:
                self.finished = True
                return
        index = self.index
        frame = self.source.load(index, truth=False)
        self.index += 1
        stereo = self.to_message(frame)
        self.publish("camera.stereo", stereo)
        self.publish("camera.frame", info_message(frame, stereo.header), counted=False)
        # ground truth is read only while it is published: the option on and someone subscribed to
        # camera.truth; asked after the frame went out, so with the routes that carried the frame
        if self.config.ground_truth and self.has_subscribers("camera.truth"):
            gt = truth_message(self.source.load(index, truth=True), stereo.header)
            if gt is not None:
                self.publish("camera.truth", gt, counted=False)
        self.frame_id += 1
        period = 1.0 / self.config.rate_hz
        # absolute schedule keeps the mean rate; after a stall it restarts instead of bursting
        self.next_due = self.next_due + period if now - self.next_due < period else now + period

    def to_message(self, frame) -> m.StereoFrame:
        return stereo_message(frame, self.frame_id, time.time_ns(), right_grey=self.config.right_grey,
                              ego_mask=self._ego_cells(frame.camera.width, frame.camera.height))

    def _ego_cells(self, width: int, height: int):
        """The configured ego mask as the cells every frame carries, built once per image size
        (ValueError naming the mask when it does not fit this camera's images)."""
        if self.config.ego_mask is None:
            return None
        cached = getattr(self, "_ego", None)
        if cached is None or cached[0] != (self.config.ego_mask, width, height):
            cells = cells_from_mask(ego_mask_array(self.config.ego_mask, width, height))
            self._ego = cached = ((self.config.ego_mask, width, height), cells)
        return cached[1]

    def status_extra(self) -> dict:
        source = getattr(self, "source", None)
        return {"cached_frames": source.available() if source else 0, "source_done": bool(source and source.done),
                "frame_cache": bool(getattr(source, "decoded", None)),
                "next_frame_id": getattr(self, "frame_id", 0)}

    def _close_source(self) -> None:
        close = getattr(getattr(self, "source", None), "close", None)
        if close:
            close()

    def teardown(self) -> None:
        self._close_source()
