"""FPHT at the camera's resolution: the Lost and Found rig at 2048 px focal length, two bands.

A 5 cm box at 20 m is 8 px tall here (6 px of front face): found. A painted rectangle and a cast
shadow of the same image size, and the strip of road a high curb hides from the right camera,
are not obstacles.
"""

import numpy as np
import pytest

from services.common.bands import band_layout
from services.common.stixels import firm, tentative
from services.eval.metric import ignore_band_px, match_frame
from services.fpht.config import FphtConfig
from services.fpht.step import fpht_columns, fpht_step
from tests.fpht import scenes

pytestmark = pytest.mark.slow

# The default γ (12; 4 per far-band point, with the clusters decided by their sum of T) was chosen
# with the fusion on held-out frames (FphtConfig.gamma); a 5 cm box at 20 m scores T ≈ 20–40, so the
# box is looked for at γ = 16 in both bands, stricter than the default. The things that must not be obstacles are checked at that point and at the defaults.
SENSITIVE = dict(gamma=16.0, gamma_far=16.0)


def run(name, **cfg):
    r = scenes.scene_native(name)
    frame, disp = scenes.native_messages(name)
    cols, diag = fpht_columns(frame, disp, FphtConfig(**cfg))
    cols = firm(cols)  # FPHT's own output; the tentative tier is the fusion's (tests/fusion)
    return r, cols, diag, match_frame(cols, r.labels, r.instances, ignore_band_px(r.camera.fx))


def footprint(name):
    """Pixels where the scene differs from the plain road (the marking / shadow)."""
    plain = scenes.scene_native("flat").left.astype(np.int16)
    return np.abs(scenes.scene_native(name).left.astype(np.int16) - plain).max(axis=2) > 6


def test_box_of_5_cm_at_20_m_is_found_in_the_far_band():
    r, cols, _, m = run("box5", **SENSITIVE)
    (obj,) = r.objects
    assert obj["height_px"] <= 10  # really a tiny obstacle at this resolution
    assert m.detected == {obj["instance_id"]}
    tp = np.flatnonzero(m.tp)
    assert np.median(cols["distance_m"][tp]) == pytest.approx(obj["gt_distance_m"], rel=0.05)
    bands = band_layout(r.camera, FphtConfig().split_m)
    assert bands.owner(cols["v_bottom"][tp]).all()  # found at the input's resolution
    assert m.n_fp == 0


def test_the_far_band_decides_with_its_own_gamma():
    r, _, _, m = run("box5", gamma=1000.0, gamma_far=16.0)  # the near band could not find anything
    assert m.detected == {r.objects[0]["instance_id"]}
    _, _, _, m = run("box5", gamma=16.0, gamma_far=1000.0)
    assert m.detected == set()  # the box stands in the far band: its γ decides


def test_points_too_weak_for_fpht_are_published_as_tentative_stixels():
    """At a far-band γ no patch on the 5 cm box reaches, FPHT's own output has nothing on it, but the
    tentative tier (points from γ 2, the same tested patches) puts stixels there, marked tentative,
    for the fusion to weigh against UON; without the tier there are none."""
    r = scenes.scene_native("box5")
    frame, disp = scenes.native_messages("box5")
    strict = dict(gamma=1000.0, gamma_far=1000.0)
    cols, diag = fpht_columns(frame, disp, FphtConfig(**strict))
    assert len(firm(cols)["u"]) == 0
    weak = tentative(cols)
    m = match_frame(weak, r.labels, r.instances, ignore_band_px(r.camera.fx))
    assert m.detected == {r.objects[0]["instance_id"]} and (weak["tentative"] == 1).all()
    assert diag["far"].tentative + diag["near"].tentative == len(weak["u"])
    off, _ = fpht_columns(frame, disp, FphtConfig(**strict, tentative_min_cluster_t_sum=None))
    assert len(off["u"]) == 0


def test_a_cluster_of_weak_points_is_decided_by_its_sum():
    """No patch on the box reaches T = 45, yet its points together do: the cluster's evidence is
    the sum of its patches' statistics (FphtConfig.min_cluster_t_sum)."""
    grey = dict(chroma="off")  # T of the grey test alone (the chroma channels add to it)
    r, _, _, m = run("box5", gamma_far=45.0, min_cluster_t_sum=0.0, **grey)
    assert m.detected == set()
    r, _, _, m = run("box5", gamma_far=4.0, min_cluster_t_sum=45.0, **grey)
    assert m.detected == {r.objects[0]["instance_id"]} and m.n_fp == 0


def _grey_as_the_plain_road(box, flat):
    """The box scene's colour with the plain road's luminance: RGB + (Y_flat − Y_box) on every
    channel keeps R − G and R + G − 2B and makes the grey image the empty road's."""
    from services.stereo.sgm import to_grey

    y = lambda img: to_grey(img).astype(np.float32)  # noqa: E731 (the matchers' own conversion)
    return np.clip(np.rint(box.astype(np.float32) + (y(flat) - y(box))[..., None]), 0, 255).astype(np.uint8)


def test_a_box_the_grey_images_do_not_show_is_found_in_colour():
    """Cargo of the road's grey value but another colour: the grey test sees plain road, the
    chroma channels (FphtConfig.chroma) see the box."""
    import dataclasses

    from services.stereo.sgm import to_grey

    box, flat = scenes.scene_native("box5"), scenes.scene_native("flat")
    frame, _ = scenes.native_messages("box5")
    left, right = _grey_as_the_plain_road(box.left, flat.left), _grey_as_the_plain_road(box.right, flat.right)
    assert np.abs(to_grey(left).astype(int) - to_grey(flat.left).astype(int)).max() <= 1  # no box in grey
    frame = dataclasses.replace(frame, left=left, right=right)
    disp = scenes._stereo_step(())(frame)
    (obj,) = box.objects
    found = {}
    for chroma in ("off", "far", "bands"):
        cols, diag = fpht_columns(frame, disp, FphtConfig(chroma=chroma))
        found[chroma] = match_frame(cols, box.labels, box.instances, ignore_band_px(box.camera.fx))
        assert (diag["far"].chroma_tested > 0) == (chroma != "off")
        assert (diag["near"].chroma_tested > 0) == (chroma == "bands")  # "far": the near band tests grey only
    assert found["off"].detected == set()
    for chroma in ("far", "bands"):
        assert found[chroma].detected == {obj["instance_id"]} and found[chroma].n_fp == 0


def test_one_grid_tests_colour_only_when_asked_for_all():
    """A frame without a far band (input no wider than the processing width) is one grid: "bands" tests
    it grey, as the detector's one-grid call does; "all" adds the chroma channels there too."""
    from proto.messages import Disparity, Header, StereoFrame
    from services.fpht.detector import detect

    r = scenes.scene("box")
    disp, cam = scenes.sgm("box")
    frame = StereoFrame(header=Header("t", 0, 0), camera=r.camera, left=r.left, right=r.right)
    dmsg = Disparity(header=Header("t", 0, 0), camera=cam, disparity=disp, input_width=r.camera.width)
    for chroma in ("bands", "all"):
        cfg = FphtConfig(chroma=chroma, gamma=16.0)
        cols, diag = fpht_columns(frame, dmsg, cfg)
        assert (diag["all"].chroma_tested > 0) == (chroma == "all")
        np.testing.assert_array_equal(cols["u"], detect(r.left, r.right, disp, cam, cfg)["u"])


def test_a_grey_right_image_is_tested_grey_and_counted():
    from services.camera.laf import FrameRef, LafFrame
    from services.camera.sources import stereo_message

    frame, disp = scenes.native_messages("box5")
    grey = stereo_message(LafFrame(ref=FrameRef("t", 0, 0), left=frame.left, right=frame.right, camera=frame.camera),
                          0, 0, right_grey=True)
    assert grey.right.ndim == 2
    cols, diag = fpht_columns(grey, disp, FphtConfig(chroma="far"))
    off, _ = fpht_columns(frame, disp, FphtConfig(chroma="off"))
    assert diag["far"].grey_input == 1 and diag["far"].chroma_tested == 0
    for k in ("u", "v_top", "v_bottom", "disparity"):
        np.testing.assert_array_equal(cols[k], off[k])
    _, colour = fpht_columns(frame, disp, FphtConfig(chroma="far"))
    assert colour["far"].grey_input == 0


def test_the_far_band_leaves_nearer_surfaces_to_the_near_band():
    """The far band's SGM range ends near the road's disparity at its last row; the parked car
    reaches into its rows nearer than that. Those points are counted and not the far band's.
    By default the car's patches are not even tested: SGM's values at the range's end count as a
    tall surface (FphtConfig.skip_tall_share)."""
    from services.common.geometry import road_disparity

    r, cols, diag, _ = run("car", skip_tall_share=None)
    assert diag["far"].nearer > 0 and diag["far"].on_tall == 0
    bands = band_layout(r.camera, FphtConfig().split_m)
    limit = float(road_disparity(np.array([bands.far.v1 - 1]), r.camera)[0])
    assert (cols["disparity"][bands.owner(cols["v_bottom"])] <= limit).all()
    _, _, off, _ = run("car", far_range_limit=False, skip_tall_share=None)
    assert off["far"].nearer == 0
    _, cols, skipped, _ = run("car")
    assert skipped["far"].on_tall > 0 and skipped["far"].tested < diag["far"].tested
    assert skipped["far"].nearer < diag["far"].nearer
    assert (cols["disparity"][bands.owner(cols["v_bottom"])] <= limit).all()


def test_box_is_missed_at_half_resolution():
    """Why the far band exists: the same frame processed on the half-resolution grid only."""
    r = scenes.scene_native("box5")
    frame, disp = scenes.native_messages("box5", bands=False)
    assert disp.far_disparity is None
    cols, _ = fpht_columns(frame, disp, FphtConfig(**SENSITIVE))
    m = match_frame(cols, r.labels, r.instances, ignore_band_px(r.camera.fx))
    assert m.detected == set()


@pytest.mark.parametrize("gamma", [SENSITIVE["gamma"], FphtConfig().gamma])
@pytest.mark.parametrize("name", ["mark5", "shadow5"])
def test_marking_and_shadow_of_the_box_size_are_not_obstacles(name, gamma):
    r, cols, _, m = run(name, gamma=gamma)
    area = footprint(name)
    assert area.sum() > 100  # the marking / shadow is really in the image
    hits = [i for i in range(len(cols["u"]))
            if area[cols["v_top"][i]:cols["v_bottom"][i] + 1, cols["u"][i]:cols["u"][i] + cols["width"][i]].any()]
    assert hits == []
    assert m.n_fp == 0


@pytest.mark.parametrize("gamma", [SENSITIVE["gamma"], FphtConfig().gamma])
def test_strip_beside_a_high_curb_is_not_an_obstacle(gamma):
    """A 25 cm curb hides a strip of road beside it from the right camera; being lower than the
    obstacles looked for, it is no occluder for the visibility test: the strip is tested, and
    must come out as free space."""
    r, cols, _, m = run("curb", gamma=gamma)
    assert m.n_fp == 0


@pytest.mark.parametrize("gamma", [SENSITIVE["gamma"], FphtConfig().gamma])
def test_road_a_parked_car_hides_is_counted_untestable(gamma):
    _, _, flat, _ = run("flat", gamma=gamma)
    _, _, car, _ = run("car", gamma=gamma)
    hidden = car["far"].untestable + car["near"].untestable
    assert hidden > flat["far"].untestable + flat["near"].untestable + 20


def test_nothing_beside_a_parked_car_is_an_obstacle():
    assert run("car")[3].n_fp == 0
    # the 12 px reach of the tall-surface test is what clears the column left of its receding side
    assert run("car", tall_surface_reach_px=8)[3].n_fp > 0


def test_road_beside_a_near_obstacles_left_edge_is_not_an_obstacle():
    """Left of a near box's left edge lies road the right camera cannot see; a patch there passes
    on the edge's columns and, placed at its centre, would make a stixel on that road. Its
    evidence lies right of its own cell, so it is left out and counted (FphtConfig.edge_strip)."""
    r, cols, off, m_off = run("box_near_edge", edge_strip="off")
    (obj,) = r.objects
    left_edge = obj["bbox"][0]
    assert m_off.n_fp >= 1  # without the rule: a false positive ...
    fp = np.flatnonzero(m_off.fp)
    assert (cols["u"][fp] + cols["width"][fp] <= left_edge).all()  # ... just left of the box
    assert off["near"].beside_edge == 0
    _, _, on, m_on = run("box_near_edge")
    assert m_on.n_fp == 0
    assert m_on.detected == {obj["instance_id"]}
    assert on["near"].beside_edge > 0
    assert on["far"].beside_edge == 0  # 'near': the far band's points are all kept


def test_near_band_stixels_are_stixel_width_input_px_wide():
    r, cols, _, m = run("box_near")
    (obj,) = r.objects
    assert m.detected == {obj["instance_id"]}
    bands = band_layout(r.camera, FphtConfig().split_m)
    near = ~bands.owner(cols["v_bottom"])
    assert (m.tp & near).any()  # found by the near band, at half resolution
    assert (cols["width"][near] == FphtConfig().stixel_width_px).all()  # 8 input px, not 8 of its grid


def test_far_band_stixels_are_narrower_for_its_few_pixel_obstacles():
    cfg = FphtConfig(**SENSITIVE)
    r, cols, _, m = run("box5", **SENSITIVE)
    far = band_layout(r.camera, cfg.split_m).owner(cols["v_bottom"])
    assert far.any() and (cols["width"][far] <= cfg.far_stixel_width_px).all() and cfg.far_stixel_width_px == 4
    wide = run("box5", **SENSITIVE, far_stixel_width_px=None)[1]
    assert (wide["width"] > cfg.far_stixel_width_px).any()  # the band width is what sets it


def test_the_far_band_grid_has_2_px_columns_and_the_near_band_keeps_its_own():
    cfg = FphtConfig(**SENSITIVE)
    _, _, dense, m2 = run("box5", **SENSITIVE)
    _, _, coarse, m4 = run("box5", **SENSITIVE, far_stride_u_px=None)
    assert cfg.far_stride_u_px == 2 and cfg.stride_u_px == 4
    far2, far4 = dense["far"].patches, coarse["far"].patches
    assert abs(far2 - 2 * far4) <= far4 // 100  # one more grid column per row at most
    assert dense["near"].patches == coarse["near"].patches
    # the T-sum rules scale with the patch density, so the box is decided alike on both grids
    assert m2.detected == m4.detected == {scenes.scene_native("box5").objects[0]["instance_id"]}


def test_step_publishes_input_pixels_and_the_nominal_width():
    frame, disp = scenes.native_messages("box5")
    out = fpht_step(frame, disp, FphtConfig())
    assert out.stixel_width == 8  # in two bands the width is in input pixels, in both bands
    assert (out.width <= 8).all() and len(out) > 0
    assert (out.u >= 0).all() and (out.u + out.width <= frame.camera.width).all()
    assert (out.v_bottom < frame.camera.height).all()
