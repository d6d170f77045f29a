"""The Stixel World on rendered scenes (512 × 256): exact ground-truth disparity, and SGM once."""

from __future__ import annotations

import numpy as np
import pytest

from services.common.geometry import LAF_CAMERA_2048, horizon_row
from services.eval.metric import ignore_band_px, match_frame
from services.stixels.dp import segment_columns, stixel_world
from services.stixels.kernel import GROUND, OBJECT, SKY

render_mod = pytest.importorskip("services.camera.synth.render")
scene_mod = pytest.importorskip("services.camera.synth.scene")

pytestmark = pytest.mark.slow
CAM = LAF_CAMERA_2048.scaled(512)
CAR = dict(shape="box", distance_m=15.0, lateral_m=0.0, width_m=1.8, height_m=1.4, depth_m=1.0)


@pytest.fixture(scope="module")
def car_scene():
    return render_mod.render(scene_mod.simple_scene(obstacles=[CAR]), CAM, noise_sigma=1.0, seed=0)


@pytest.fixture(scope="module")
def open_road():
    return render_mod.render(scene_mod.simple_scene(walls=False), CAM, noise_sigma=1.0, seed=0)


def judge(cols, r):
    return match_frame(cols, r.labels, r.instances, ignore_band_px(CAM.fx))


def test_car_sized_box_gives_object_stixels_at_its_distance(car_scene):
    r = car_scene
    gt = r.objects[0]
    cols = stixel_world(r.disparity, CAM)
    m = judge(cols, r)
    assert m.detected == {gt["instance_id"]}
    assert not m.fp.any()
    u0, v0, u1, v1 = gt["bbox"]
    on_box = m.tp
    # every band lying inside the box's columns holds one true-positive stixel at the box's distance
    bands = set(range(-(-u0 // 8) * 8, (u1 + 1) // 8 * 8, 8))
    assert bands <= set(cols["u"][on_box].tolist())
    np.testing.assert_allclose(cols["distance_m"][on_box], gt["gt_distance_m"], rtol=0.03)
    np.testing.assert_allclose(cols["v_bottom"][on_box], v1, atol=4)
    np.testing.assert_allclose(cols["height_m"][on_box], gt["height_m"], rtol=0.15)


def test_flat_road_gives_ground_only(open_road):
    r = open_road
    seg = segment_columns(r.disparity, CAM)
    labels = seg.label_image()
    road = r.labels == 1
    road[: int(horizon_row(CAM)) + 3] = False  # the last rows before the horizon are a few px of disparity
    assert (labels[road] == GROUND).mean() > 0.98
    assert not judge(stixel_world(r.disparity, CAM), r).fp.any()


def test_sky_above_the_horizon(open_road, car_scene):
    for r in (open_road, car_scene):
        labels = segment_columns(r.disparity, CAM).label_image()
        sky = np.isinf(r.depth)
        assert (labels[sky] == SKY).mean() > 0.93
        assert not (labels[int(horizon_row(CAM)) + 4:] == SKY)[:, 8:-8].any()  # none on the road
    # over the box: object up to its top edge, then sky
    labels = segment_columns(car_scene.disparity, CAM).label_image()
    u0, v0, u1, v1 = car_scene.objects[0]["bbox"]
    column = labels[:, (u0 + u1) // 2]
    assert column[v0 + 3: v1 - 3].tolist() == [OBJECT] * (v1 - v0 - 6)
    assert np.all(column[: v0 - 4] == SKY)


def test_sgm_disparity_still_finds_the_box(car_scene):
    sgm = pytest.importorskip("services.stereo.sgm")
    from services.stereo.config import StereoConfig

    r = car_scene
    disparity, cam = sgm.compute_disparity(r.left, r.right, CAM, StereoConfig(processing_width=512))
    cols = stixel_world(disparity, cam)
    m = judge(cols, r)
    assert m.detected == {r.objects[0]["instance_id"]}
    assert m.tp.sum() >= 5
    np.testing.assert_allclose(np.median(cols["distance_m"][m.tp]), r.objects[0]["gt_distance_m"], rtol=0.1)
