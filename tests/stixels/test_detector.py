"""The baselines in the pipeline's call shape."""

from __future__ import annotations

import numpy as np
import pytest

from services.stixels.detector import as_probabilities, baseline_methods
from services.stixels.dp import stixel_world
from tests.stixels.scenes import CAM, add_box, flat_road
from tests.stixels.test_dp import heat_map


def test_both_baselines_are_offered_and_match_the_pure_function():
    d = flat_road()
    top, bottom = add_box(d, 30.0, 200, 240, 0.6)
    mask = np.zeros(d.shape, bool)
    mask[top: bottom + 1, 200:240] = True
    probs = heat_map(d, mask)
    methods = baseline_methods()
    assert set(methods) == {"stixels", "semantic-stixels"}
    plain = methods["stixels"](None, None, d, CAM, probs)
    sem = methods["semantic-stixels"](None, None, d, CAM, probs)
    assert plain["u"].tolist() == stixel_world(d, CAM)["u"].tolist() == []
    assert sem["u"].tolist() == stixel_world(d, CAM, probs=probs)["u"].tolist() == [200, 208, 216, 224, 232]


def test_wire_heat_maps_are_accepted():
    p = np.array([[[0, 255]], [[255, 0]], [[0, 0]]], np.uint8)
    np.testing.assert_allclose(as_probabilities(p)[:, 0, 0], [0, 1, 0])
    with pytest.raises(ValueError, match="uint8"):
        as_probabilities(p.astype(np.int32))


def test_semantic_stixels_need_the_heat_map():
    with pytest.raises(ValueError, match="heat map"):
        baseline_methods()["semantic-stixels"](None, None, flat_road(), CAM, None)
