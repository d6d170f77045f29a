"""The reverse test (services/fpht/reverse.py) on rendered scenes at the camera's resolution.

A box stands off the road: its right-image patch, sent back to the left image by the road plane,
lands beside the box, so the reverse statistic is as large as the forward one. Paint and shadow lie
on the road: the road plane explains their right-image patch in the left image, T_r ≤ 0, whatever
obstacle disparity a forward test might have claimed for them.
"""

import numpy as np
import pytest

from services.common.geometry import road_disparity
from services.eval.metric import ignore_band_px, match_frame
from services.fpht.config import FphtConfig
from services.fpht.hypotheses import prepare
from services.fpht.reverse import Channel, reverse_statistic
from services.fpht.step import fpht_columns
from services.stereo.sgm import to_grey
from tests.fpht import scenes

pytestmark = pytest.mark.slow

P = 8


def _patches_over(name):
    """Patch corners (every 2 px) over where the scene differs from the plain road, and its rows."""
    r = scenes.scene_native(name)
    plain = scenes.scene_native("flat").left.astype(np.int16)
    rows, cols = np.nonzero(np.abs(r.left.astype(np.int16) - plain).max(axis=2) > 6)
    vs, us = np.meshgrid(np.arange(rows.min() - P // 2, rows.max() - P // 2 + 1, 2),
                         np.arange(cols.min() - P // 2, cols.max() - P // 2 + 1, 2), indexing="ij")
    return r, vs.ravel(), us.ravel(), rows.max()


def _prepared(r, top):
    """The grey pair prepared from row ``top`` on as the forward test prepares it."""
    cfg = FphtConfig()
    return Channel.of(prepare(to_grey(r.left).astype(np.float32), to_grey(r.right).astype(np.float32), top,
                   presmooth_sigma=cfg.presmooth_sigma_px, phases=cfg.subpixel_phases,
                   interpolation=cfg.interpolation, sigma_min=cfg.noise_sigma_min))


def _reverse(r, vs, us, alpha, compiled=True):
    return reverse_statistic([_prepared(r, int(vs.min()))], vs, us, P, np.full(len(vs), alpha, np.float32),
                             r.camera, model_sigma_px=FphtConfig().model_sigma_px, compiled=compiled)


@pytest.mark.parametrize("name", ["box5", "mark5"])
def test_compiled_equals_the_vectorised_code(name):
    """The numba loop (services.fpht.kernels.reverse_points) gives the numpy code's T_r to float32
    rounding, patches at the image's left and right edges (replicated border) included."""
    r, vs, us, _ = _patches_over(name)
    w = r.left.shape[1]
    vs = np.concatenate([vs, np.full(4, vs.min())])
    us = np.concatenate([us, [0, 1, w - P - 1, w - P]])
    alpha = float(np.median(r.disparity[r.labels >= 2])) if name == "box5" else 20.0
    ref, got = (_reverse(r, vs, us, alpha, compiled=c) for c in (False, True))
    assert np.count_nonzero(ref) > len(vs) // 2  # textured right patches, tested
    np.testing.assert_allclose(got, ref, rtol=2e-4, atol=0.05)
    assert np.array_equal(got > 16.0, ref > 16.0)


def test_a_box_passes_the_reverse_test_at_its_own_disparity():
    r, vs, us, _ = _patches_over("box5")
    (obj,) = r.objects
    alpha = float(np.median(r.disparity[r.instances == obj["instance_id"]]))
    t = _reverse(r, vs, us, alpha)
    assert t.max() > 16.0  # the sensitive γ of tests/fpht/test_native.py


@pytest.mark.parametrize("name", ["mark5", "shadow5"])
def test_paint_and_shadow_fail_it_at_any_nearby_obstacle_disparity(name):
    """An obstacle plane standing where the paint lies (the road's disparity at its lowest row) or a
    little nearer: the road plane explains the right image at least as well in every patch."""
    r, vs, us, bottom = _patches_over(name)
    d = float(road_disparity(np.array([bottom]), r.camera)[0])
    for alpha in (d, d + 0.5):
        assert _reverse(r, vs, us, alpha).max() < 1.0


def test_the_box_is_still_found():
    r = scenes.scene_native("box5")
    frame, disp = scenes.native_messages("box5")
    (obj,) = r.objects
    for on in (True, False):
        cols, _ = fpht_columns(frame, disp, FphtConfig(reverse_test=on, gamma=16.0, gamma_far=16.0))
        m = match_frame(cols, r.labels, r.instances, ignore_band_px(r.camera.fx))
        assert m.detected == {obj["instance_id"]} and m.n_fp == 0


def test_the_points_it_removes_are_counted():
    """At a permissive working point the plain road scene gives points; those the reverse test
    removes are exactly the difference in points, counted as inconsistent."""
    loose = dict(gamma=2.0, gamma_far=2.0, min_cluster_t_sum=0.0, min_stixel_t_sum=0.0, near_min_stixel_t_sum=0.0,
                 near_min_cluster_points=1)
    frame, disp = scenes.native_messages("flat")
    _, off = fpht_columns(frame, disp, FphtConfig(reverse_test=False, **loose))
    _, on = fpht_columns(frame, disp, FphtConfig(reverse_test=True, **loose))
    for band in ("far", "near"):
        assert off[band].inconsistent == 0
        assert on[band].points == off[band].points - on[band].inconsistent
    assert on["far"].inconsistent + on["near"].inconsistent > 0


def test_no_points_no_work_and_rows_it_was_not_prepared_for_are_refused():
    r = scenes.scene_native("flat")
    prepared = [_prepared(r, 200)]
    assert reverse_statistic(prepared, np.zeros(0, int), np.zeros(0, int), P, np.zeros(0), r.camera).shape == (0,)
    with pytest.raises(ValueError, match="above the prepared rows"):
        reverse_statistic(prepared, np.array([190]), np.array([300]), P, np.array([20.0]), r.camera)


def test_the_evidence_both_directions_agree_on_decides_the_clusters():
    """reverse_evidence (an option, off by default): a point counts min(T, T_r). The box is found
    either way; on the plain road at a permissive working point no stixel's evidence (−llr) grows
    with it and some shrinks."""
    r = scenes.scene_native("box5")
    frame, disp = scenes.native_messages("box5")
    (obj,) = r.objects
    for on in (False, True):
        cols, _ = fpht_columns(frame, disp, FphtConfig(reverse_evidence=on, gamma=16.0, gamma_far=16.0))
        assert match_frame(cols, r.labels, r.instances, ignore_band_px(r.camera.fx)).detected == {obj["instance_id"]}
    loose = dict(gamma=2.0, gamma_far=2.0, min_cluster_t_sum=10.0, min_stixel_t_sum=5.0, near_min_stixel_t_sum=5.0,
                 near_min_cluster_points=1)
    frame, disp = scenes.native_messages("flat")
    out = {}
    for on in (False, True):
        cols, _ = fpht_columns(frame, disp, FphtConfig(reverse_evidence=on, **loose))
        out[on] = {(int(u), int(v)): -float(l) for u, v, l in zip(cols["u"], cols["v_bottom"], cols["llr"])}
    shared = set(out[False]) & set(out[True])
    assert shared
    assert all(out[True][k] <= out[False][k] + 1e-4 for k in shared)
    assert sum(out[True][k] for k in shared) < sum(out[False][k] for k in shared) - 0.5
