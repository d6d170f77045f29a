"""Road profile from the v-disparity: per-row lowest significant peak and a robust piecewise fit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from services.common.geometry import road_disparity
from services.stixels.config import StixelWorldConfig
from services.stixels.road import estimate_road, road_profile, v_disparity
from tests.stixels.scenes import CAM, add_box, flat_road, noisy


def rows_below(cam, margin: float = 4.0) -> np.ndarray:
    true = road_disparity(np.arange(cam.height, dtype=float), cam)
    return np.nonzero(true > margin * 0.19)[0]


class TestVDisparity:
    def test_counts_per_row_and_bin(self):
        d = np.array([[0.2, 0.7, 0.7, 0.0], [3.9, np.nan, np.inf, 4.0]], np.float32)
        counts = v_disparity(d, 0.5, 4.0)
        assert counts.shape == (2, 8)
        assert counts[0].tolist() == [1, 2, 0, 0, 0, 0, 0, 0]
        assert counts[1].tolist() == [0, 0, 0, 0, 0, 0, 0, 1]  # 4.0 is past the last bin

    def test_rejects_integer_maps(self):
        with pytest.raises(ValueError, match="float"):
            v_disparity(np.zeros((4, 4), np.int16), 0.5, 4.0)


class TestEstimate:
    def test_flat_road_is_recovered(self):
        road, fitted = estimate_road(flat_road(), CAM)
        rows = rows_below(CAM)
        assert fitted
        np.testing.assert_allclose(road[rows], road_disparity(rows, CAM), atol=0.15)
        assert np.all(road[: int(rows[0]) - 8] == 0)

    def test_follows_the_data_when_the_rig_pitches_more_than_calibrated(self):
        actual = dataclasses.replace(CAM, pitch_rad=CAM.pitch_rad + 0.01)  # ~1.1 px more at every row
        d = flat_road(actual)
        add_box(d, 15.0, 200, 268, 1.5, actual)
        road = road_profile(noisy(d, seed=1), CAM)  # estimated with the calibrated camera
        rows = rows_below(actual, margin=20)  # near the horizon the fit extrapolates
        truth = road_disparity(rows, actual)
        assert np.abs(road_disparity(rows, CAM) - truth).min() > 1.0
        np.testing.assert_allclose(road[rows], truth, atol=0.35)

    def test_raised_sidewalks_that_outnumber_the_road_do_not_lift_it(self):
        d = flat_road()
        lifted = d * 1.12  # a surface 12 % nearer at every row, wider than the road
        d[:, :150] = lifted[:, :150]
        d[:, 362:] = lifted[:, 362:]
        road = road_profile(d, CAM)
        # where the two surfaces lie more than a histogram bin apart (d > 6 px: 0.7 px) they separate
        rows = np.nonzero(road_disparity(np.arange(CAM.height, dtype=float), CAM) > 6.0)[0]
        np.testing.assert_allclose(road[rows], road_disparity(rows, CAM), atol=0.2)

    def test_too_few_samples_fall_back_to_the_calibrated_road(self):
        d = np.zeros((CAM.height, CAM.width), np.float32)
        road, fitted = estimate_road(d, CAM)
        assert not fitted
        true = np.maximum(road_disparity(np.arange(CAM.height, dtype=float), CAM), 0)
        np.testing.assert_allclose(road, true, atol=1e-4)

    def test_crest_profile_bends_below_the_flat_road(self):
        # a road that falls away with distance: beyond ~20 m the disparity is below the flat one
        cfg = StixelWorldConfig()
        v = np.arange(CAM.height, dtype=float)
        flat = road_disparity(v, CAM)
        z = 125.95 / np.maximum(flat, 1e-3)  # fx·B at 512 px
        crest = np.where(z > 20, flat * (1 - 0.004 * (z - 20)), flat)
        crest = np.where(flat > 0, crest, 0.0)
        d = np.repeat(np.maximum(crest, 0)[:, None], CAM.width, 1).astype(np.float32)
        road = road_profile(d, CAM, cfg)
        rows = np.nonzero(crest > 1.0)[0]
        err_fit = np.abs(road[rows] - crest[rows])
        err_flat = np.abs(flat[rows] - crest[rows])
        assert err_fit.max() < 0.5 * err_flat.max()

    def test_bad_camera_width(self):
        with pytest.raises(ValueError, match="camera width"):
            estimate_road(flat_road(), CAM.scaled(1024))
