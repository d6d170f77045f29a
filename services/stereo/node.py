"""The stereo process: stereo pair in, SGM disparity (processing resolution) out, keyed by frame_id.

Stereo paces the pipeline. Each camera frame it takes it first publishes as ``stereo.frame`` (UON
and FPHT work on exactly these, UON's heat map while SGM runs), then its disparity. It takes a new
camera frame only while fewer than ``max_in_flight`` of its frames are unfinished downstream (the
fusion has neither published nor dropped them); meanwhile it holds the newest camera frame, and
one a newer frame replaces is given up with that reason. On two cores this turns frames that UON
or FPHT would each skip their own way (degraded fused frames, queues that grow the latency) into
frames skipped once, at the entrance, by every stage alike.
"""

from __future__ import annotations

import collections

from proto import messages as m
from services.common.runtime import Input, Service
from services.stereo.config import StereoConfig
from services.stereo.step import StereoStep

FUSION = "fusion"


class StereoNode(Service):
    name = "stereo"
    config_model = StereoConfig
    # the fusion's outcomes (fused frames, its drop records) tell which frames are finished
    # (under overload one can be overwritten: the frame it finished then leaves the books by timeout)
    inputs = [Input("camera.stereo"), Input("fusion.stixels", depth=16, frames=False),
              Input("dropped", depth=16, parts={"stage": FUSION}, frames=False)]

    def setup(self) -> None:
        self.step = StereoStep(self.config)
        self.in_flight: collections.OrderedDict = collections.OrderedDict()  # frame key -> published at
        self.held: m.StereoFrame | None = None
        self.held_payload = b""  # the held frame as received: handed on unchanged
        self.last_answer = float("-inf")  # when the fusion last finished one of this node's frames
        self.held_back = 0  # camera frames given up while the pipeline was full
        self.unanswered = 0  # frames the fusion did not finish within in_flight_timeout_s

    def on_config(self, new: StereoConfig) -> None:
        self.step = StereoStep(new)  # builds first: a failure leaves the old matcher running

    def handle(self, stream: str, msg) -> None:
        if stream == "camera.stereo":
            if self.held is not None:
                self.held_back += 1
                self.drop(self.held.header, f"skipped: a newer frame came while {len(self.in_flight)} frames "
                                            "were in flight downstream")
            self.held, self.held_payload = msg, self.payload
        elif self.in_flight.pop((msg.header.source, msg.header.frame_id), None) is not None:
            self.last_answer = self.clock()
        self._match_if_free()

    def tick(self) -> None:
        now, timeout = self.clock(), self.config.in_flight_timeout_s
        while self.in_flight and now - next(iter(self.in_flight.values())) > timeout:
            self.in_flight.popitem(last=False)
            self.unanswered += 1
        self._match_if_free()

    def _pipeline_full(self) -> bool:
        limit = self.config.max_in_flight
        if limit is None or self.clock() - self.last_answer > self.config.in_flight_timeout_s:
            return False  # no gate, or no fusion answering: match what comes
        return len(self.in_flight) >= limit

    def _match_if_free(self) -> None:
        if self.held is None or self._pipeline_full():
            return
        frame, payload, self.held = self.held, self.held_payload, None
        self.publish_encoded("stereo.frame", payload, received_on="camera.stereo")
        self.publish("stereo.disparity", self.step(frame))
        self.in_flight[(frame.header.source, frame.header.frame_id)] = self.clock()

    def status_extra(self) -> dict:
        return {"in_flight": len(getattr(self, "in_flight", ())), "held_back": getattr(self, "held_back", 0),
                "unanswered": getattr(self, "unanswered", 0)}
