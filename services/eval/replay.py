"""Evaluation of a recording (``lostcargo eval --replay IN.mcap``).

A recording of the running system carries the camera frames, their ground truth (``camera.truth``,
joined by frame) and what the channels published (uon/fpht/fusion stixels, the heat map). Those outputs are scored as they were
recorded: the figures are the running system's own. A recording of camera frames alone is run
through the services' steps instead (exactly as ``eval --data`` does).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from proto import ProtoError
from proto import messages as m
from proto.schema import decode
from services.camera.laf import FrameRef, LafFrame
from services.fusion.config import FusionConfig
from services.fusion.pipeline import table_methods
from services.uon.inference import dequantise

OUTPUT_STREAMS = {"uon.stixels": "uon", "fpht.stixels": "fpht", "fusion.stixels": "fusion"}
HEATMAP_STREAM = "uon.heatmap"


class ReplayError(ValueError):
    """A recording that cannot be evaluated; the message says why."""


@dataclass
class RecordedOutputs:
    stixels: dict[str, m.StixelFrame] = field(default_factory=dict)  # "uon" | "fpht" | "fusion"
    obstacle_u8: np.ndarray | None = None  # the heat map's p(obstacle) channel, uint8 p·255


def laf_frame(frame: m.StereoFrame, truth: m.CameraTruth | None) -> LafFrame:
    """A recorded camera frame and its ``camera.truth`` as the evaluation's frame (truth required)."""
    if truth is None:
        raise ReplayError(f"camera frame {frame.header.frame_id} ({frame.header.source}) has no ground truth "
                          "(camera.truth) in the recording; record with the camera's ground_truth option on")
    scene, _, stem = frame.header.source.rpartition("/")
    try:
        ref = FrameRef.parse(stem, scene or None)
    except ValueError:  # a source that is not a Lost and Found stem: name it by its frame id
        ref = FrameRef("recording", 0, frame.header.frame_id)
    return LafFrame(ref=ref, left=frame.left, right=frame.right, camera=frame.camera, disparity=truth.disparity,
                    labels=truth.labels, instances=truth.instances)


def recorded_outputs(path) -> dict[tuple[str, int], RecordedOutputs]:
    """(source, frame_id) → what the channels published for that frame."""
    from services.record.reader import open_recording

    out: dict[tuple[str, int], RecordedOutputs] = collections.defaultdict(RecordedOutputs)
    with open_recording(path) as rec:
        wanted = [s for s in (*OUTPUT_STREAMS, HEATMAP_STREAM) if s in rec.streams]
        for msg in rec.messages(wanted) if wanted else ():
            try:
                if msg.stream == HEATMAP_STREAM:
                    hm = decode(msg.payload, m.HeatMap)
                    out[(hm.header.source, hm.header.frame_id)].obstacle_u8 = np.array(hm.probs[1])
                else:
                    st = decode(msg.payload, m.StixelFrame)
                    out[(st.header.source, st.header.frame_id)].stixels[OUTPUT_STREAMS[msg.stream]] = st
            except ProtoError as exc:
                raise ReplayError(f"{path}: a {msg.stream} message does not decode: {exc}") from None
    return dict(out)


def methods_of(outputs: RecordedOutputs, cfg: FusionConfig) -> dict[str, dict]:
    """The evaluation's methods from recorded messages, formed as the offline pipeline forms them."""
    return table_methods(outputs.stixels.get("uon"), outputs.stixels.get("fpht"), outputs.stixels["fusion"], cfg)


def replayed_frames(path) -> Iterator[tuple[m.StereoFrame, LafFrame]]:
    """Each recorded camera frame with its ground truth (joined from ``camera.truth`` by frame)."""
    from services.record.reader import frames_with_truth

    for frame, truth in frames_with_truth(path):
        yield frame, laf_frame(frame, truth)
