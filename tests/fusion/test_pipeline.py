"""The in-process pipeline on a rendered pair: real SGM and FPHT, the UON channel replaced by an
oracle heat map made from the ground truth (the network is tested in tests/uon)."""

import functools

import numpy as np
import pytest

from services.camera.synth.render import render
from services.camera.synth.scene import simple_scene
from services.common.geometry import LAF_CAMERA_2048
from services.eval.metric import ignore_band_px, match_frame
from services.fpht.config import FphtConfig
from services.fpht.step import fpht_step
from services.fusion.config import FusionConfig
from services.fusion.detect_command import detection_document
from services.fusion.pipeline import METHODS, Pipeline
from services.stereo.config import StereoConfig
from services.stereo.step import StereoStep
from services.uon.config import UonConfig
from services.uon.step import UonStep

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene():
    cam = LAF_CAMERA_2048.scaled(512)
    spec = simple_scene(obstacles=[dict(shape="box", distance_m=12, lateral_m=0.0, width_m=0.5, height_m=0.35,
                                        depth_m=0.3)])
    return render(spec, cam, noise_sigma=1.0, seed=0)


class OracleModel:
    """UON replaced by the ground truth: 0.9 on the true class at the input size."""

    def __init__(self, scene) -> None:
        lab = scene.labels
        cls = np.where(lab == 1, 0, np.where(lab >= 2, 1, 2))
        self.probs = np.full((3,) + lab.shape, 0.05, np.float32)
        np.put_along_axis(self.probs, cls[None], 0.9, axis=0)

    def predict(self, left, input_width=None):
        return self.probs


def oracle_pipeline(scene, processing_width, with_fpht=True, prob_variants=None):
    stereo_cfg = StereoConfig(processing_width=processing_width, num_disparities=48)
    # the oracle stands in for the network on the whole image (the "full" view)
    uon_cfg = UonConfig(input_width=scene.camera.width, stixel_width=4, min_confidence=0.0, view="full")
    return Pipeline(
        stereo=StereoStep(stereo_cfg),
        uon=UonStep(uon_cfg, OracleModel(scene)),
        fpht=functools.partial(fpht_step, cfg=FphtConfig(stixel_width_px=4)) if with_fpht else None,
        prob_variants=prob_variants,
    )


def instance_ids(scene):
    return set(np.unique(scene.instances[scene.instances > 0]).tolist())


@pytest.mark.parametrize("processing_width", [512, 256])
def test_every_method_in_input_pixels_at_any_processing_width(scene, processing_width):
    res = oracle_pipeline(scene, processing_width).run(scene.left, scene.right, scene.camera)
    assert res.disparity.disparity.shape == (processing_width // 2, processing_width)
    assert res.disparity.input_width == 512
    assert set(METHODS) <= set(res.methods)
    band = ignore_band_px(scene.camera.fx)
    # the oracle UON finds the obstacle, so OR does, wherever the grid is
    for name in ("uon", "fusion-or"):
        assert match_frame(res.methods[name], scene.labels, scene.instances, band).detected == instance_ids(scene)
    cands = res.candidates
    assert len(cands["u"]) == len(res.methods["fusion-or"]["u"])
    assert np.all((cands["confidence"] >= 0) & (cands["confidence"] <= 1))
    kept = res.methods["fusion-prob"]
    thr = FusionConfig().p_thresh  # the pipeline's default fusion config
    assert len(kept["u"]) > 0
    assert np.all(kept["confidence"] >= thr) and len(kept["u"]) == int((cands["confidence"] >= thr).sum())
    # the methods are the published messages' stixels
    assert res.methods["uon"]["u"].tolist() == res.stixels["uon"].u.tolist()
    assert res.methods["fusion-prob"]["u"].tolist() == res.stixels["fusion"].u.tolist()
    for k in ("stereo", "uon", "fpht", "fusion", "total"):
        assert res.timings_ms[k] >= 0


@pytest.mark.parametrize("processing_width", [512, 256])
def test_fusion_prob_keeps_a_confident_uon_obstacle(scene, processing_width):
    res = oracle_pipeline(scene, processing_width, with_fpht=False,
                          prob_variants={"everything": {"p_thresh": 0.0}}).run(scene.left, scene.right, scene.camera)
    assert len(res.methods["everything"]["u"]) == len(res.methods["fusion-or"]["u"])
    m = match_frame(res.methods["fusion-prob"], scene.labels, scene.instances, ignore_band_px(scene.camera.fx))
    assert m.detected == instance_ids(scene)
    assert np.all(res.methods["fusion-prob"]["p_fpht"] == 0.5)  # no FPHT channel: neutral


def test_detection_document_matches_the_published_layout(scene):
    res = oracle_pipeline(scene, 512).run(scene.left, scene.right, scene.camera)
    doc = detection_document(res)
    assert set(doc) == {"stixels", "methods", "timings_ms"}
    assert set(doc["methods"]) >= set(METHODS)
    assert len(doc["stixels"]) == len(doc["methods"]["fusion-prob"]) > 0
    s = doc["stixels"][0]
    assert list(s) == ["u", "width", "v_top", "v_bottom", "disparity", "distance_m", "height_m", "confidence",
                       "p_uon", "p_fpht", "p_disp", "channels"]
    assert all(st["confidence"] >= FusionConfig().p_thresh for st in doc["stixels"])
    assert set(s["channels"]) <= {"uon", "fpht"} and s["channels"]
    near = [st["distance_m"] for st in doc["stixels"] if st["distance_m"] is not None]
    assert near and min(abs(d - 12.0) for d in near) < 1.5
