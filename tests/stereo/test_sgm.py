"""SGM disparity: config validation, OpenCV's conventions handled once, accuracy on a rendered road."""

import numpy as np
import pytest
from pydantic import ValidationError

from services.stereo.config import StereoConfig
from services.stereo.encoding import decode_laf, encode_laf, to_input_resolution
from services.stereo.sgm import compute_disparity, left_right_check, pair_to_grey, to_grey
from tests.fpht import scenes


class TestConfig:
    @pytest.mark.parametrize("field,value", [("num_disparities", 40), ("block_size", 4), ("p2", 100),
                                             ("mode", "fast"), ("processing_width", 10)])
    def test_bad_values_name_the_field(self, field, value):
        with pytest.raises(ValidationError) as err:
            StereoConfig(**{field: value})
        assert field in str(err.value) or field.replace("_", " ") in str(err.value)

    def test_defaults_are_the_documented_ones(self):
        cfg = StereoConfig()
        assert (cfg.processing_width, cfg.mode, cfg.num_disparities % 16) == (1024, "sgbm_3way", 0)

    def test_unknown_fields_are_refused(self):
        with pytest.raises(ValidationError):
            StereoConfig(numDisparities=64)


class TestGrey:
    def test_rgb_and_grey_agree(self):
        rgb = np.random.default_rng(0).integers(0, 255, (8, 9, 3), dtype=np.uint8)
        grey = to_grey(rgb)
        assert grey.shape == (8, 9) and grey.dtype == np.uint8
        assert np.array_equal(to_grey(grey), grey)

    def test_16_bit_pair_shares_one_scale(self):
        a = np.full((4, 4), 1000, np.uint16)
        b = np.full((4, 4), 2000, np.uint16)
        ga, gb = pair_to_grey(a, b)
        assert int(gb[0, 0]) == 255 and abs(int(ga[0, 0]) - 128) <= 1

    @pytest.mark.parametrize("bad", [np.zeros((4, 4, 2), np.uint8), np.zeros((4, 4), np.float32)])
    def test_bad_images_say_what_came(self, bad):
        with pytest.raises(ValueError, match="left"):
            pair_to_grey(bad, bad)

    def test_mismatched_pair_is_refused(self):
        with pytest.raises(ValueError, match="differ in shape"):
            pair_to_grey(np.zeros((4, 4), np.uint8), np.zeros((4, 5), np.uint8))


class TestEncoding:
    def test_round_trip_to_1_256_px(self):
        d = np.array([[0.0, 0.5, 12.34, 100.0]], np.float32)
        back = decode_laf(encode_laf(d))
        assert back[0, 0] == 0.0
        assert np.allclose(back[0, 1:], d[0, 1:], atol=1 / 512)

    def test_upsampling_scales_values_and_keeps_invalid(self):
        d = np.array([[0.0, 2.0], [4.0, 0.0]], np.float32)
        up = to_input_resolution(d, 4, 4)
        assert up.shape == (4, 4) and up[0, 0] == 0.0 and up[0, 3] == 4.0 and up[3, 0] == 8.0


def test_left_right_check_keeps_consistent_and_drops_inconsistent_pixels():
    # left pixel u with disparity 2 matches right pixel u - 2, whose own disparity must agree
    left = np.array([[0, 0, 2, 2, 2, 2]], np.float32)
    right = np.array([[2, 2.5, 5, 0, 0, 0]], np.float32)
    out = left_right_check(left, right, 1.0)
    # u=2 -> 2 (kept), u=3 -> 2.5 (within 1 px, kept), u=4 -> 5 (dropped), u=5 -> invalid (dropped)
    assert out.tolist() == [[0, 0, 2, 2, 0, 0]]


class TestOnRenderedRoad:
    def test_road_disparity_is_accurate_and_invalid_is_zero(self):
        r = scenes.scene("flat")
        disp, cam = scenes.sgm("flat")
        assert disp.dtype == np.float32 and disp.shape == (cam.height, cam.width)
        assert disp.min() >= 0.0
        road = (r.labels == 1) & (r.disparity > 0) & (disp > 0)
        err = np.abs(disp - r.disparity)[road]
        assert np.median(err) < 0.3
        assert np.mean(err > 3) < 0.02
        assert (disp[(r.labels == 1)] > 0).mean() > 0.8  # the road is mostly matched

    def test_processing_width_scales_disparity_and_camera(self):
        r = scenes.scene("flat")
        disp, cam = compute_disparity(r.left, r.right, r.camera, StereoConfig(processing_width=512))
        assert disp.shape == (256, 512) and cam.width == 512 and cam.fx == pytest.approx(r.camera.fx / 2)
        v = 400  # a road row of the 1024 image; at half width it is row 200 with half the disparity
        full = np.median(r.disparity[v, 400:600])
        half = np.median(disp[v // 2, 200:300][disp[v // 2, 200:300] > 0])
        assert half == pytest.approx(full / 2, abs=0.3)

    def test_camera_of_another_size_is_refused(self):
        r = scenes.scene("flat")
        with pytest.raises(ValueError, match="does not match the camera"):
            compute_disparity(r.left[:, :500], r.right[:, :500], r.camera, StereoConfig())
