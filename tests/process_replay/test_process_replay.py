"""Each node's step on the checked-in recording reproduces the stored reference outputs.

A failure here means a step computes something else than before. When that is intended, run
``.venv/bin/python -m tests.process_replay.replay --update`` and commit the new reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.process_replay import replay


@pytest.fixture(scope="module")
def outputs():
    return replay.outputs(replay.recorded_frames())


@pytest.fixture(scope="module")
def reference():
    with np.load(replay.REFERENCE) as ref:
        return dict(ref)


def test_the_recording_holds_camera_frames():
    frames = replay.recorded_frames()
    assert [f.header.frame_id for f in frames] == list(range(len(replay.SCENES)))
    assert all(f.camera.width == replay.WIDTH for f in frames)


def test_every_step_reproduces_its_reference(outputs, reference):
    problems = replay.differences(outputs, reference)
    assert not problems, ("step outputs changed (intended? run `python -m tests.process_replay.replay --update`):\n"
                          + "\n".join(problems[:20]))
    assert any(len(v) for k, v in outputs.items() if k.endswith("/fusion/u")), "no fused stixels to compare"


@pytest.mark.parametrize("change", ["stixel moved", "heat map", "disparity", "stixel gone"])
def test_a_changed_output_is_reported(outputs, change):
    moved = dict(outputs)
    key = next(k for k, v in outputs.items() if k.endswith("/fusion/u") and len(v))
    if change == "stixel moved":
        moved[key] = outputs[key] + 1
    elif change == "heat map":
        k = next(k for k in outputs if k.endswith("/heatmap"))
        moved[k] = outputs[k].copy()
        moved[k][1, :10] = 255 - moved[k][1, :10]
    elif change == "disparity":
        k = next(k for k in outputs if k.endswith("/disparity"))
        moved[k] = outputs[k] + 0.5
    else:
        del moved[key]
    assert replay.differences(moved, outputs), change
