"""SGM in two bands: the far band at the input's resolution over the range its road needs, the
near band at the processing width, one processing-resolution disparity for every consumer."""

import numpy as np
import pytest

from proto import messages as m
from proto.schema import decode, encode
from services.common.bands import band_layout
from services.common.geometry import LAF_CAMERA_2048, road_disparity
from services.stereo.config import FAR_SPLIT_M, StereoConfig
from services.stereo.sgm import compute_banded, far_num_disparities, stereo_bands
from services.stereo.step import StereoStep
from tests.fpht import scenes

pytestmark = pytest.mark.slow

CFG = StereoConfig(processing_width=scenes.NATIVE_PROCESSING_WIDTH)


def test_far_band_range_follows_the_road_it_covers():
    b = band_layout(LAF_CAMERA_2048, StereoConfig().split_m)
    nd = far_num_disparities(LAF_CAMERA_2048, b.far.v1, 0)
    assert nd % 16 == 0 and road_disparity(b.far.v1 - 1, LAF_CAMERA_2048) <= nd < 64
    assert far_num_disparities(LAF_CAMERA_2048, b.far.v1, 16) == nd + 16


def test_far_band_is_at_input_resolution_and_accurate_on_the_road():
    r = scenes.scene_native("flat")
    out = compute_banded(r.left, r.right, r.camera, CFG)
    b = band_layout(r.camera, CFG.split_m, near_scale=CFG.processing_width / r.camera.width)
    assert out.far_row0 == b.far.v0 and out.far.shape == (b.far.rows, r.camera.width)
    gt = r.disparity[b.far.v0:b.far.v1]
    road = (r.labels[b.far.v0:b.far.v1] == 1) & (gt > 0) & (out.far > 0)
    assert road.sum() > 1000
    assert np.median(np.abs(out.far - gt)[road]) < 0.5  # input px


def test_processing_disparity_takes_the_far_band_above_the_near_band():
    r = scenes.scene_native("flat")
    out = compute_banded(r.left, r.right, r.camera, CFG)
    s = CFG.processing_width / r.camera.width
    b = stereo_bands(r.camera, CFG)
    assert out.disparity.shape == (out.camera.height, out.camera.width) == (192, 384)
    v = int(np.floor(b.near.v0 * s)) - 2  # a processing row just above the near band
    src = 2 * v - out.far_row0  # processing pixel (v, u) samples input pixel (2v, 2u)
    np.testing.assert_allclose(out.disparity[v, ::4], out.far[src, ::8] * s, atol=1e-6)
    assert (out.disparity[: int(b.far.v0 * s) - 1] == 0).all()  # above the far band: not matched


def test_near_band_is_matched_from_the_top_of_the_tall_surface_test():
    # FPHT's tall-surface test reads up to 0.96 m above a stixel's foot: at the split distance those
    # rows lie above the top of a 0.6 m obstacle, and stereo's near band covers them
    lay, obstacle_top = stereo_bands(LAF_CAMERA_2048, StereoConfig()), band_layout(LAF_CAMERA_2048, FAR_SPLIT_M)
    assert StereoConfig().near_top_m == pytest.approx(1.6 * 0.6)
    reach = LAF_CAMERA_2048.fy * 0.96 / FAR_SPLIT_M
    assert lay.near.v0 == pytest.approx(lay.split_row - reach, abs=1) and lay.near.v0 < obstacle_top.near.v0 - 30
    assert (lay.far.v0, lay.far.v1) == (obstacle_top.far.v0, obstacle_top.far.v1)


def test_inputs_at_the_processing_width_get_one_grid():
    r = scenes.scene_native("flat")
    out = compute_banded(r.left, r.right, r.camera, CFG.model_copy(update={"processing_width": 768}))
    assert out.far is None and out.disparity.shape == (384, 768)


def test_step_message_round_trips_with_its_far_band():
    r = scenes.scene_native("flat")
    frame = m.StereoFrame(header=m.Header(source="t", frame_id=1, stamp_ns=0), camera=r.camera,
                          left=r.left, right=r.right)
    msg = StereoStep(CFG.model_copy(update={"wire_float16": True}))(frame)
    back = decode(encode(msg), m.Disparity)
    assert back.far_disparity.dtype == np.float16 and back.input_width == 768
    np.testing.assert_array_equal(back.far_disparity, msg.far_disparity)
