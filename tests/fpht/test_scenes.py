"""FPHT on rendered scenes with known answers (1024×512, the processing width)."""

import numpy as np
import pytest

from services.common.geometry import road_disparity
from services.common.stixels import FIELDS
from services.eval.metric import ignore_band_px, match_frame
from services.fpht.config import FphtConfig
from services.fpht.detector import detect
from tests.fpht import scenes

pytestmark = pytest.mark.slow

# the box is looked for at the sensitive point γ = 16 (see tests/fpht/test_native.py): the default
# γ is the working point of at most 0.5 false positives per frame at 2048 px input. On this
# one-grid 1024 px path the default cell lift (half a 4 px stride, chosen at 2048 px) leaves the
# box's stixel 47 % on the box, a miss under the metric: the cells stay centred here.
SENSITIVE = dict(gamma=16.0, cell_lift=0.0)


def run(name, **cfg):
    r = scenes.scene(name)
    disp, cam = scenes.sgm(name)
    return r, detect(r.left, r.right, disp, cam, FphtConfig(**cfg))


def judged(r, cols):
    return match_frame(cols, r.labels, r.instances, ignore_band_px(r.camera.fx))


def test_box_of_20_cm_at_20_m_is_found_at_its_distance():
    r, cols = run("box", **SENSITIVE)
    m = judged(r, cols)
    (obj,) = r.objects
    assert m.detected == {obj["instance_id"]}
    tp = m.tp
    dist = np.median(cols["distance_m"][tp])
    assert dist == pytest.approx(obj["gt_distance_m"], rel=0.05)
    assert (cols["llr"][tp] < 0).all() and (cols["confidence"][tp] > 0.5).all()
    # nothing else on the road; a stixel beside the box (fattened past the ignore band) may be
    u0, v0, u1, v1 = obj["bbox"]
    for i in np.flatnonzero(m.fp):
        assert u0 - 16 <= cols["u"][i] <= u1 + 16 and v0 - 8 <= cols["v_top"][i] <= v1 + 8


def test_the_one_grids_tentative_tier_is_an_option():
    """With the firm γ out of reach the box has no stixel; the one grid's tentative tier (off by
    default) finds it from points of T > 4, marked tentative."""
    strict = dict(SENSITIVE, gamma=1000.0)
    r, cols = run("box", **strict)
    assert len(cols["u"]) == 0
    r, cols = run("box", **strict, tentative_gamma_grid=4.0)
    assert judged(r, cols).detected == {r.objects[0]["instance_id"]} and (cols["tentative"] == 1).all()


def test_the_one_grid_leaves_out_road_beside_a_near_obstacles_left_edge():
    """On the one grid of a narrower input the road beside a near box's left edge, hidden from the
    right camera, gives fewer false positives with the edge-strip rule (FphtConfig.edge_strip)."""
    r, off = run("box_edge_8m", edge_strip="off")
    _, on = run("box_edge_8m")
    m_off, m_on = judged(r, off), judged(r, on)
    (obj,) = r.objects
    assert m_off.n_fp >= 2
    assert (off["u"][m_off.fp] + off["width"][m_off.fp] <= obj["bbox"][0]).all()  # all left of the box
    assert m_on.n_fp < m_off.n_fp
    assert m_on.detected == m_off.detected == {obj["instance_id"]}


@pytest.mark.parametrize("cfg", [SENSITIVE, {}])
@pytest.mark.parametrize("name", ["mark", "shadow"])
def test_marking_and_shadow_of_the_same_size_are_not_obstacles(name, cfg):
    r, cols = run(name, **cfg)
    area = scenes.footprint_mask(name, r.labels.shape)
    assert area.sum() > 50  # the marking / shadow is really in the image
    hits = [i for i in range(len(cols["u"]))
            if area[cols["v_top"][i]:cols["v_bottom"][i] + 1, cols["u"][i]:cols["u"][i] + cols["width"][i]].any()]
    assert hits == []
    assert judged(r, cols).n_fp == 0


def test_crest_profile_does_not_turn_into_obstacles():
    r, cols = run("crest")
    assert judged(r, cols).n_fp == 0
    # the road really bends away from the flat model, so a fixed flat-road slant would not do
    road_rows = np.flatnonzero(((r.labels == 1) & (r.disparity > 0)).sum(axis=1) > 20)
    rows = road_rows[:20]  # the farthest visible road, just before the crest
    gt = np.array([np.median(r.disparity[v][(r.labels[v] == 1) & (r.disparity[v] > 0)]) for v in rows])
    assert np.abs(gt - road_disparity(rows, r.camera)).max() > 0.5


def test_the_decision_is_made_on_intensities_not_on_sgm():
    """With SGM withheld (the flat road's disparity everywhere) the box is still found."""
    r = scenes.scene("box")
    _, cam = scenes.sgm("box")
    road_only = np.broadcast_to(np.maximum(road_disparity(np.arange(cam.height), cam), 0)[:, None],
                                (cam.height, cam.width)).astype(np.float32)
    cols = detect(r.left, r.right, road_only, cam, FphtConfig(**SENSITIVE))
    m = judged(r, cols)
    assert m.detected == {r.objects[0]["instance_id"]}
    assert np.median(cols["distance_m"][m.tp]) == pytest.approx(r.objects[0]["gt_distance_m"], rel=0.05)


def test_an_empty_scene_gives_empty_columns_with_every_field():
    r = scenes.scene("flat")
    disp, cam = scenes.sgm("flat")
    blank = np.full_like(r.left, 90)
    cols = detect(blank, blank, disp, cam, FphtConfig())
    assert set(cols) == set(FIELDS) and all(len(v) == 0 for v in cols.values())


def test_inputs_are_checked():
    r = scenes.scene("flat")
    disp, cam = scenes.sgm("flat")
    with pytest.raises(ValueError, match="camera"):
        detect(r.left, r.right, disp[:, :100], cam, FphtConfig())
    with pytest.raises(ValueError, match="differ in shape"):
        detect(r.left, r.right[:, :100], disp, cam, FphtConfig())
