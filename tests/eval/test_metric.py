"""The object metric on hand-made label images with known answers."""

import math

import numpy as np
import pytest

from services.common.stixels import make_columns
from services.eval.metric import FrameTruth, MetricConfig, evaluation_masks, ignore_band_px, instance_distance_m, match_frame


def scene():
    """60×100 image: background rows 0-19, free space below; one obstacle instance at rows 40-49,
    columns 40-59 (class 2, instance 2001), another at rows 40-49, columns 80-89 (instance 3001)."""
    labels = np.zeros((60, 100), np.uint8)
    labels[20:, :] = 1
    labels[40:50, 40:60] = 2
    labels[40:50, 80:90] = 3
    inst = np.zeros_like(labels, dtype=np.int32)
    inst[40:50, 40:60] = 2001
    inst[40:50, 80:90] = 3001
    return labels, inst


def stixel(u, v_top, v_bottom, width=4):
    return dict(u=u, width=width, v_top=v_top, v_bottom=v_bottom)


def cols_of(*stixels):
    n = len(stixels)
    return make_columns(n, **{k: [s[k] for s in stixels] for k in ("u", "width", "v_top", "v_bottom")})


class TestMatchFrame:
    def test_stixel_exactly_half_on_free_space_is_not_a_false_positive(self):
        labels, inst = scene()
        # rows 16..23: 4 rows background (16-19), 4 rows free space (20-23) -> exactly 50 %
        m = match_frame(cols_of(stixel(0, 16, 23)), labels, inst, band_px=3)
        assert m.free_fraction[0] == pytest.approx(0.5)
        assert not m.fp[0] and not m.tp[0]

    def test_stixel_just_over_half_on_free_space_is_a_false_positive(self):
        labels, inst = scene()
        # rows 17..23: 3 background, 4 free -> 4/7
        m = match_frame(cols_of(stixel(0, 17, 23)), labels, inst, band_px=3)
        assert m.free_fraction[0] == pytest.approx(4 / 7)
        assert m.fp[0] and m.n_fp == 1

    def test_stixel_inside_the_ignore_band_is_neither(self):
        labels, inst = scene()
        # just left of the obstacle (columns 36-39, within 5 px of column 40): all free space, all ignored
        s = stixel(36, 40, 49)
        assert not match_frame(cols_of(s), labels, inst, band_px=5).fp[0]
        # without the band the same stixel is a false positive
        assert match_frame(cols_of(s), labels, inst, band_px=0).fp[0]
        # further away (columns 20-23) the band does not reach
        assert match_frame(cols_of(stixel(20, 40, 49)), labels, inst, band_px=5).fp[0]

    def test_stixel_on_background_is_neither(self):
        labels, inst = scene()
        m = match_frame(cols_of(stixel(50, 0, 15)), labels, inst, band_px=5)
        assert not m.fp[0] and not m.tp[0] and m.detected == set()

    def test_two_stixels_on_one_instance_detect_it_once(self):
        labels, inst = scene()
        m = match_frame(cols_of(stixel(40, 40, 49), stixel(48, 38, 49)), labels, inst, band_px=5)
        assert m.tp.tolist() == [True, True]
        assert m.instance.tolist() == [2001, 2001]
        assert m.detected == {2001}
        assert m.n_fp == 0

    def test_stixel_mostly_on_band_and_partly_on_obstacle_is_not_a_true_positive(self):
        labels, inst = scene()
        # columns 57-62: 3 on the obstacle, 3 in the band -> 50 % obstacle, not more
        m = match_frame(cols_of(stixel(57, 40, 49, width=6)), labels, inst, band_px=5)
        assert not m.tp[0] and not m.fp[0]

    def test_true_positive_is_credited_to_the_instance_with_most_pixels(self):
        labels, inst = scene()
        m = match_frame(cols_of(stixel(80, 40, 49, width=10)), labels, inst, band_px=5)
        assert m.detected == {3001}

    def test_stixel_outside_the_image_is_clipped(self):
        labels, inst = scene()
        m = match_frame(cols_of(stixel(98, 50, 70, width=8)), labels, inst, band_px=0)
        assert m.free_fraction[0] == pytest.approx(1.0)  # only rows 50-59, columns 98-99 remain
        assert m.fp[0]
        m = match_frame(cols_of(stixel(200, 10, 20)), labels, inst, band_px=0)
        assert not m.fp[0] and not m.tp[0]

    def test_thresholds_are_config_values(self):
        labels, inst = scene()
        c = cols_of(stixel(0, 16, 23))
        assert match_frame(c, labels, inst, 3, MetricConfig(fp_overlap=0.4)).fp[0]

    def test_empty_columns(self):
        labels, inst = scene()
        m = match_frame(make_columns(0), labels, inst, band_px=5)
        assert m.tp.shape == (0,) and m.n_fp == 0 and m.detected == set()

    def test_shape_mismatch_is_refused(self):
        labels, inst = scene()
        with pytest.raises(ValueError, match="instances shape"):
            match_frame(make_columns(0), labels, inst[:10], band_px=5)


def test_instances_without_obstacle_pixels_cannot_be_detected():
    labels, inst = scene()
    inst[0, 0] = 4001  # an id on background: no stixel can be credited to it
    assert FrameTruth(labels, inst, band_px=2).instance_ids() == {2001, 3001}


def test_band_removes_free_space_near_obstacles_only():
    labels, _ = scene()
    free, obst = evaluation_masks(labels, band_px=2)
    assert not free[45, 38] and not free[45, 61] and free[45, 37] and free[45, 62]
    assert obst.sum() == 300


def test_ignore_band_matches_the_papers_10_px_at_2048():
    assert ignore_band_px(2268.36, 0.25) == pytest.approx(9.9, abs=0.05)
    with pytest.raises(ValueError):
        ignore_band_px(0.0)


def test_instance_distance_from_median_disparity():
    d = np.zeros((4, 4), np.float32)
    d[:2, :2] = [[10.0, 10.0], [10.0, 12.0]]
    mask = np.zeros((4, 4), bool)
    mask[:3, :2] = True  # two of the six pixels have no disparity
    dist, reliable = instance_distance_m(d, mask, fx_px=1000.0, baseline_m=0.2)
    assert dist == pytest.approx(1000 * 0.2 / 10.0) and reliable
    assert instance_distance_m(np.zeros((4, 4)), mask, 1000.0, 0.2) == (math.inf, False)
