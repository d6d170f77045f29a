"""The column DP on hand-built disparity maps: known boxes on a flat road."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from proto.messages import CHANNEL_STIXELS
from services.common.geometry import horizon_row
from services.common.stixels import FIELDS
from services.stixels.config import StixelWorldConfig
from services.stixels.dp import segment_columns, stixel_world
from services.stixels.kernel import GROUND, OBJECT, SKY
from tests.stixels.scenes import CAM, add_box, flat_road, noisy

HORIZON = horizon_row(CAM)


def heat_map(d: np.ndarray, obstacle: np.ndarray | None = None, as_class: int = 1, p: float = 0.95) -> np.ndarray:
    """(3, H, W) probabilities: free space where the road is valid, background elsewhere, and
    ``as_class`` on the ``obstacle`` mask."""
    q = (1.0 - p) / 2
    probs = np.full((3,) + d.shape, q, np.float32)
    probs[0][d > 0] = p
    probs[2][d <= 0] = p
    if obstacle is not None:
        probs[:, obstacle] = q
        probs[as_class][obstacle] = p
    return probs


class TestBox:
    @pytest.mark.parametrize("noise", [False, True])
    def test_car_sized_box_gives_object_stixels_at_its_distance(self, noise):
        d = flat_road()
        top, bottom = add_box(d, 15.0, 200, 268, 1.5)  # 1.8 m × 1.5 m at 15 m
        if noise:
            d = noisy(d)
        cols = stixel_world(d, CAM)
        inside = (cols["u"] >= 200) & (cols["u"] + cols["width"] <= 268)
        # every band fully inside the box has one obstacle stixel, and nothing lies off the box
        assert sorted(cols["u"][inside].tolist()) == list(range(200, 264, 8))
        assert np.all((cols["u"] + cols["width"] > 200) & (cols["u"] < 268))
        np.testing.assert_allclose(cols["distance_m"][inside], 15.0, rtol=0.02)
        # at the foot the road's disparity is within σ = 1 px of the box's for σ / slant ≈ 5 rows:
        # a cell or two either way is a tie the model cannot break
        np.testing.assert_allclose(cols["v_bottom"][inside], bottom, atol=4)
        np.testing.assert_allclose(cols["v_top"][inside], top, atol=3)
        np.testing.assert_allclose(cols["height_m"][inside], 1.5, rtol=0.1)
        assert set(cols) == set(FIELDS)
        assert np.all(cols["channels"] == CHANNEL_STIXELS)
        assert np.all(cols["n_points"][inside] > 0)
        assert np.all((cols["confidence"] > 0.5) & (cols["confidence"] <= 1.0))

    def test_box_segment_sits_between_ground_and_the_road_behind(self):
        d = flat_road()
        top, bottom = add_box(d, 15.0, 200, 268, 0.8)
        seg = segment_columns(d, CAM)
        band = seg.band == 28  # u 224..231, inside the box
        assert seg.cls[band].tolist() == [GROUND, OBJECT, GROUND, SKY]
        assert seg.k_bottom[band][0] == 0
        assert seg.v_top[band][-1] == 0  # the sky reaches the top

    def test_object_above_object_is_farther(self):
        d = flat_road()
        add_box(d, 25.0, 200, 264, 4.0)  # a tall wall behind ...
        add_box(d, 10.0, 200, 264, 0.8)  # ... and a box in front of it
        seg = segment_columns(d, CAM)
        band = seg.band == 28
        objects = seg.disparity[band][seg.cls[band] == OBJECT]
        assert len(objects) >= 2
        assert np.all(np.diff(objects) < 0)  # bottom-up: disparities fall
        # the box hides the wall's foot: only the box stands on visible road
        cols = stixel_world(d, CAM)
        np.testing.assert_allclose(cols["distance_m"][cols["u"] == 224], [10.0], rtol=0.02)

    def test_two_obstacles_in_one_band_when_the_road_shows_between_them(self):
        d = flat_road()
        add_box(d, 25.0, 200, 264, 1.0)
        add_box(d, 10.0, 200, 264, 0.4)  # low enough to leave the far box's foot in view
        cols = stixel_world(d, CAM)
        np.testing.assert_allclose(np.sort(cols["distance_m"][cols["u"] == 224]), [10.0, 25.0], rtol=0.03)


class TestFlatRoad:
    @pytest.mark.parametrize("noise", [False, True])
    def test_flat_road_is_ground_only(self, noise):
        d = flat_road()
        if noise:
            d = noisy(d, seed=3)
        seg = segment_columns(d, CAM)
        assert seg.road_fitted
        assert set(seg.cls.tolist()) == {GROUND, SKY}
        assert len(stixel_world(d, CAM)["u"]) == 0
        labels = seg.label_image()
        assert np.all(labels[int(np.ceil(HORIZON)) + 2:] == GROUND)

    def test_sky_above_the_horizon(self):
        d = flat_road()
        labels = segment_columns(d, CAM).label_image()
        assert np.all(labels[: int(HORIZON) - 1] == SKY)

    def test_sky_above_a_box_that_crosses_the_horizon(self):
        d = flat_road()
        top, _ = add_box(d, 20.0, 100, 164, 2.0)
        assert top < HORIZON
        seg = segment_columns(d, CAM)
        labels = seg.label_image()
        assert np.all(labels[: top - 2, 104:160] == SKY)
        assert np.all(labels[top + 2: int(HORIZON), 104:160] == OBJECT)


class TestSemanticStixels:
    def test_semantics_find_a_low_far_box_the_disparity_alone_misses(self):
        d = flat_road()
        top, bottom = add_box(d, 30.0, 200, 240, 0.6)  # 11 rows: its disparity departs < 2 px from the road's
        mask = np.zeros(d.shape, bool)
        mask[top: bottom + 1, 200:240] = True
        assert len(stixel_world(d, CAM)["u"]) == 0
        cols = stixel_world(d, CAM, probs=heat_map(d, mask))
        assert sorted(cols["u"].tolist()) == [200, 208, 216, 224, 232]
        np.testing.assert_allclose(cols["distance_m"], 30.0, rtol=0.06)
        np.testing.assert_allclose(cols["v_top"], top, atol=2)  # cells of 2 rows need not align with it
        np.testing.assert_allclose(cols["v_bottom"], bottom, atol=2)
        assert np.all(cols["p_uon"] > 0.8)

    def test_free_space_semantics_overrule_a_disparity_blob(self):
        d = flat_road()
        top, bottom = add_box(d, 12.0, 200, 240, 0.6)
        mask = np.zeros(d.shape, bool)
        mask[top: bottom + 1, 200:240] = True
        assert len(stixel_world(d, CAM)["u"]) == 5
        assert len(stixel_world(d, CAM, probs=heat_map(d, mask, as_class=0))["u"]) == 0

    def test_segments_carry_their_semantic_label(self):
        d = flat_road()
        top, bottom = add_box(d, 12.0, 200, 240, 0.6)
        mask = np.zeros(d.shape, bool)
        mask[top: bottom + 1, 200:240] = True
        seg = segment_columns(d, CAM, probs=heat_map(d, mask))
        band = seg.band == 27
        assert seg.cls[band].tolist() == [GROUND, OBJECT, GROUND, SKY]
        assert seg.semantic[band].tolist() == [0, 1, 0, 2]
        assert np.all(segment_columns(d, CAM).semantic == -1)

    def test_obstacle_only_option_drops_background_objects(self):
        d = flat_road()
        top, bottom = add_box(d, 12.0, 200, 240, 0.6)
        mask = np.zeros(d.shape, bool)
        mask[top: bottom + 1, 200:240] = True
        probs = heat_map(d, mask, as_class=2)  # the network calls it background (a known class)
        assert len(stixel_world(d, CAM, probs=probs)["u"]) == 5
        strict = StixelWorldConfig(semantic_obstacle_only=True)
        assert len(stixel_world(d, CAM, strict, probs)["u"]) == 0


class TestInputs:
    def test_bad_inputs_are_named(self):
        d = flat_road()
        with pytest.raises(ValueError, match="camera width"):
            stixel_world(d, CAM.scaled(1024))
        with pytest.raises(ValueError, match=r"\(H, W\)"):
            stixel_world(d[None], CAM)
        with pytest.raises(ValueError, match="float"):
            stixel_world(d.astype(np.int16), CAM)
        with pytest.raises(ValueError, match="probs shape"):
            stixel_world(d, CAM, probs=np.zeros((3, 10, 10), np.float32))
        with pytest.raises(ValueError, match="road must be"):
            segment_columns(d, CAM, road=np.zeros(5))

    def test_non_finite_disparities_are_invalid(self):
        d = flat_road()
        add_box(d, 15.0, 200, 268, 1.5)
        holes = d.copy()
        holes[::7, ::5] = np.nan
        holes[3::11, ::3] = np.inf
        a, b = stixel_world(d, CAM), stixel_world(holes, CAM)
        assert a["u"].tolist() == b["u"].tolist()

    def test_odd_sizes(self):
        cam = dataclasses.replace(CAM.scaled(509), height=255)  # last band narrower, a spare top row
        d = flat_road(cam)
        top, bottom = add_box(d, 15.0, 490, 509, 1.5, cam)
        seg = segment_columns(d, cam, StixelWorldConfig(row_step=2))
        assert seg.u.max() + seg.width[seg.u.argmax()] == 509
        assert seg.v_top.min() == 1 and seg.v_bottom.max() == 254
        cols = stixel_world(d, cam)
        assert cols["u"].max() == 504 and cols["width"][cols["u"].argmax()] == 5
