"""The shipped model (models/uon.onnx) on rendered scenes with known answers."""

import numpy as np
import pytest

from services.camera.synth.render import render
from services.camera.synth.scene import simple_scene
from services.common.geometry import LAF_CAMERA_2048
from services.eval.metric import ignore_band_px, match_frame
from services.uon.config import UonConfig
from services.uon.inference import load_checked
from services.uon.labels import OBSTACLE, classes_from_labels
from services.uon.pipeline import run_uon

CFG = UonConfig()
SHIPPED = CFG.resolved_model_path()
CAM = LAF_CAMERA_2048.scaled(1024)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def model():
    if not SHIPPED.exists():
        pytest.fail(f"the shipped model {SHIPPED} is missing (train it: see models/MODEL_CARD.md)")
    return load_checked(SHIPPED, ["CPUExecutionProvider"], (2, 1), CFG.input_width)


def _on(cols, mask):
    """Fraction of each stixel's area lying on ``mask`` (input pixels)."""
    out = []
    for u, w, v0, v1 in zip(cols["u"], cols["width"], cols["v_top"], cols["v_bottom"]):
        out.append(mask[v0:v1 + 1, u:u + w].mean())
    return np.array(out)


def test_metadata_describes_the_model(model):
    assert model.metadata["arch"] in ("fast", "googlenet")
    assert SHIPPED.stat().st_size <= 20e6


def test_finds_a_30cm_box_at_15m(model):
    box = dict(shape="box", distance_m=15.0, lateral_m=0.3, width_m=0.3, height_m=0.3, depth_m=0.3,
               color=(0.6, 0.45, 0.25))
    r = render(simple_scene(obstacles=[box], seed=3), CAM, noise_sigma=1.0, seed=3)
    cls = classes_from_labels(r.labels)
    assert (cls == OBSTACLE).sum() > 200  # the box is there, about 22 px tall
    res = run_uon(model, r.left, r.camera, CFG, r.disparity, r.right)
    on_box = _on(res.columns, cls == OBSTACLE)
    assert (on_box > 0.5).any(), f"no UON stixel on the box; stixels: {list(zip(res.columns['u'], res.columns['v_top']))}"
    hit = on_box > 0.5
    assert res.columns["distance_m"][hit] == pytest.approx(15.0, rel=0.15)
    # a false positive as the evaluation counts it: > 50 % on free space beyond the 0.25° band
    fp = match_frame(res.columns, r.labels, r.instances, ignore_band_px(CAM.fx)).n_fp
    assert fp == 0, f"{fp} UON stixels on free space"


def test_reports_nothing_on_an_empty_road(model):
    r = render(simple_scene(seed=5), CAM, noise_sigma=1.0, seed=5)
    res = run_uon(model, r.left, r.camera, CFG, r.disparity, r.right)
    assert len(res.columns["u"]) == 0, (
        f"{len(res.columns['u'])} stixels on an empty road at "
        f"{list(zip(res.columns['u'].tolist(), res.columns['v_top'].tolist()))}")


def _held_out_style(spec):
    """The scene drawn by style B's generators (never used for training data)."""
    spec.style = "B"
    return spec


def test_finds_a_30cm_box_at_15m_in_the_held_out_style(model):
    # the previous model, trained on rendered style A only, put 89 false stixels on this road
    box = dict(shape="box", distance_m=15.0, lateral_m=0.3, width_m=0.3, height_m=0.3, depth_m=0.3,
               color=(0.45, 0.15, 0.6))
    r = render(_held_out_style(simple_scene(obstacles=[box], seed=3)), CAM, noise_sigma=1.0, seed=3)
    cls = classes_from_labels(r.labels)
    res = run_uon(model, r.left, r.camera, CFG, r.disparity, r.right)
    assert (_on(res.columns, cls == OBSTACLE) > 0.5).any(), "no UON stixel on the box in style B"
    assert match_frame(res.columns, r.labels, r.instances, ignore_band_px(CAM.fx)).n_fp == 0


def test_reports_nothing_on_an_empty_road_in_the_held_out_style(model):
    r = render(_held_out_style(simple_scene(seed=13)), CAM, noise_sigma=1.0, seed=3)
    res = run_uon(model, r.left, r.camera, CFG, r.disparity, r.right)
    assert len(res.columns["u"]) == 0, f"{len(res.columns['u'])} stixels on an empty style-B road"
