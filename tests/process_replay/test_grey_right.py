"""The camera's grey right image changes no step's output: the recording replayed with its right
images made grey as the camera makes them (services.camera.sources.stereo_message) reproduces the
reference, and exactly what the colour images give."""

from __future__ import annotations

import dataclasses

import numpy as np

from services.camera.laf import FrameRef, LafFrame
from services.camera.sources import stereo_message
from tests.process_replay import replay


def _grey(frame):
    lf = LafFrame(ref=FrameRef("replay", 0, frame.header.frame_id), left=frame.left, right=frame.right,
                  camera=frame.camera)
    msg = stereo_message(lf, frame.header.frame_id, frame.header.stamp_ns, right_grey=True)
    return dataclasses.replace(msg, header=frame.header)


def test_grey_right_images_give_the_reference_outputs_exactly():
    frames = replay.recorded_frames()
    assert all(f.right.ndim == 3 for f in frames)  # the recording is colour: the comparison means something
    grey = [_grey(f) for f in frames]
    assert all(g.right.shape == f.right.shape[:2] for g, f in zip(grey, frames))
    colour_out, grey_out = replay.outputs(frames), replay.outputs(grey)
    with np.load(replay.REFERENCE) as ref:
        assert not replay.differences(grey_out, dict(ref))
    assert colour_out.keys() == grey_out.keys()
    for k in colour_out:
        np.testing.assert_array_equal(grey_out[k], colour_out[k], err_msg=k)
