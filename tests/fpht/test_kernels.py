"""The compiled kernels (services.fpht.kernels) against the vectorised numpy code they replace."""

from __future__ import annotations

import numpy as np
import pytest

from services.common.geometry import horizon_row, road_disparity, road_slant
from services.fpht.config import FphtConfig
from services.fpht.detector import (detect_grid, initial_disparity, inclined_slants, prepare_images,
                                    sgm_valid_share)
from services.fpht.hypotheses import make_grid, patch_statistics, prepare
from services.fpht import kernels
from services.fpht.visibility import hidden_share, tall_surface_mask
from tests.fpht import scenes


@pytest.fixture(scope="module")
def box():
    r = scenes.scene("box")
    disp, cam = scenes.sgm("box")
    gl, gr = prepare_images(r.left, r.right, disp.shape)
    grid = make_grid(*disp.shape, horizon_row(cam) + 2, 8, 4, 4)
    return gl, gr, disp, cam, grid


@pytest.mark.parametrize("radius", [1, 2])
def test_patch_statistics_compiled_equal_numpy(box, radius):
    gl, gr, disp, cam, grid = box
    a0 = initial_disparity(disp, grid, cam, 0.3, compiled=False)
    prepared = prepare(gl, gr, int(grid.v_s.min()), presmooth_sigma=1.0)
    kw = dict(radius=radius, radius_free=1, model_sigma_px=0.2, refine_above=4.0, prepared=prepared,
              free_slants=inclined_slants(cam, np.deg2rad(2.0), 3))
    ref = patch_statistics(gl, gr, grid, a0, road_slant(cam), compiled=False, **kw)
    got = patch_statistics(gl, gr, grid, a0, road_slant(cam), compiled=True, **kw)
    assert np.array_equal(got.valid, ref.valid) and ref.valid.sum() > 1000
    assert np.allclose(got.energy, ref.energy, rtol=1e-5)
    v = ref.valid
    # the same values to float32 rounding: 1 − ρ of a well-fitting patch keeps few digits of a float32
    # ρ (T moves by ~0.001–0.01 between summation orders; γ ≥ 9); a near tie at the edge of a sweep
    # may flip which sample the parabola starts from on a few patches
    dt = np.abs(got.t[v] - ref.t[v])
    assert np.mean(dt <= 2e-2 + 1e-4 * np.abs(ref.t[v])) > 0.999
    for name in ("alpha_o", "alpha_f"):
        da = np.abs(getattr(got, name)[v] - getattr(ref, name)[v])
        assert np.mean(da <= 1e-2) > 0.999, name  # a flat cost valley's parabola amplifies rounding
    assert np.abs(ref.t).max() > 50  # not trivially zero


def test_patch_statistics_compiled_only_for_its_patch_size(box):
    gl, gr, disp, cam, _ = box
    grid = make_grid(*disp.shape, horizon_row(cam) + 2, 6, 3, 3)
    a0 = initial_disparity(disp, grid, cam, 0.3)
    kw = dict(radius=1, presmooth_sigma=1.0, refine_above=4.0)
    a = patch_statistics(gl, gr, grid, a0, road_slant(cam), compiled=True, **kw)
    b = patch_statistics(gl, gr, grid, a0, road_slant(cam), compiled=False, **kw)
    assert np.array_equal(a.t, b.t)  # 6 px patches run the numpy code either way


def test_visibility_and_sgm_sums_compiled_equal_numpy(box):
    _, _, disp, cam, grid = box
    fy_over_fb = cam.fy / (cam.fx * cam.baseline_m)
    road_d = np.maximum(road_disparity(np.arange(disp.shape[0]), cam), 0.0)
    near = float(np.percentile(disp[disp > 0], 90))  # a band whose SGM range ended there
    for tall, near_px in ((True, np.inf), (False, np.inf), (True, near)):
        occ = tall_surface_mask(disp, fy_over_fb, 0.6, 0.5, 0.02, near_px) if tall else None
        ref = hidden_share(disp, road_d, grid, 1.0, occ)
        got = kernels.hidden_share(disp, road_d.astype(np.float32), grid.v_s.astype(np.int64),
                                   grid.u_s.astype(np.int64), grid.size, 1.0,
                                   kernels.tall_surface_mask(disp, 0.6 * fy_over_fb, 0.5, 0.02, near_px) if tall
                                   else np.ones(disp.shape, bool))
        assert np.array_equal(got, ref)
    assert (ref > 0).any()
    assert np.array_equal(initial_disparity(disp, grid, cam, 0.3, compiled=True),
                          initial_disparity(disp, grid, cam, 0.3, compiled=False))
    assert np.array_equal(sgm_valid_share(disp, grid, compiled=True), sgm_valid_share(disp, grid, compiled=False))


def test_tall_surface_mask_compiled_equal_numpy_and_its_patch_shares(box):
    from services.fpht.visibility import tall_share

    _, _, disp, cam, grid = box
    fy_over_fb = cam.fy / (cam.fx * cam.baseline_m)
    near = float(np.percentile(disp[disp > 0], 90))
    for near_px in (np.inf, near):
        ref = tall_surface_mask(disp, fy_over_fb, 0.6, 0.5, 0.02, near_px)
        got = kernels.tall_surface_mask(disp, 0.6 * fy_over_fb, 0.5, 0.02, near_px)
        assert np.array_equal(got, ref)
        share = tall_share(got, grid)
        P = grid.size
        direct = np.array([[ref[v:v + P, u:u + P].mean() for u in grid.u_s] for v in grid.v_s])
        assert np.allclose(share, direct, rtol=0, atol=1e-7)
        assert (share > 0.5).any() and (share < 0.5).any()


@pytest.mark.parametrize("seed", [0, 1])
def test_stixel_fit_and_tall_test_compiled_equal_numpy(box, seed):
    from services.fpht.detector import fit_to_disparity, on_tall_surface

    _, _, disp, cam, _ = box
    h, w = disp.shape
    rng = np.random.default_rng(seed)
    n = 300
    u = rng.integers(0, w - 16, n)
    width = rng.integers(1, 16, n)
    v_top = rng.integers(h // 2, h - 20, n)
    v_bot = v_top + rng.integers(0, 19, n)
    # stixel disparities at SGM's own values (so some agree) and some off it
    d = disp[v_bot, u + width // 2] + rng.choice([0.0, 0.3, 3.0], n).astype(np.float32)
    for drop in (None, 0.5):
        ref = fit_to_disparity(u, width, v_top, v_bot, d, disp, 0.5, 0.02, 0.2, drop, compiled=False)
        got = fit_to_disparity(u, width, v_top, v_bot, d, disp, 0.5, 0.02, 0.2, drop, compiled=True)
        for a, b in zip(got, ref):
            assert np.array_equal(a, b)
    assert (ref[1] != width).any() and (ref[0] != u).any()  # some stixels were fitted
    holed = np.where(rng.random(disp.shape) < 0.6, np.float32(0), disp)  # SGM without values on 60 % more of it
    added = 0
    for reach in (0, 8):
        for nearer in (False, True):
            ref = on_tall_surface(u, width, v_bot, d, disp, cam, 0.6, 0.5, 0.02, reach, compiled=False, nearer=nearer)
            got = on_tall_surface(u, width, v_bot, d, disp, cam, 0.6, 0.5, 0.02, reach, compiled=True, nearer=nearer)
            assert np.array_equal(got, ref) and ref.any() and not ref.all()
            by_all, by_valid = (on_tall_surface(u, width, v_bot, d, holed, cam, 0.6, 0.5, 0.02, reach, compiled=c,
                                                nearer=nearer, min_valid_share=share)
                                for c, share in ((False, None), (False, 0.3)))
            got = on_tall_surface(u, width, v_bot, d, holed, cam, 0.6, 0.5, 0.02, reach, compiled=True, nearer=nearer,
                                  min_valid_share=0.3)
            assert np.array_equal(got, by_valid)
            assert not (by_all & ~by_valid).any()  # the valid-share rule only adds
            added += int((by_valid & ~by_all).sum())
    assert added > 0


def test_hidden_behind_nearer_compiled_equal_numpy(box):
    from services.fpht.visibility import hidden_behind_nearer

    _, _, disp, cam, grid = box
    road_d = np.maximum(road_disparity(np.arange(disp.shape[0]), cam), 0.0).astype(np.float32)
    rng = np.random.default_rng(0)
    pi = rng.integers(0, len(grid.v_s), 400)
    pj = rng.integers(0, len(grid.u_s), 400)
    # obstacle planes at the road's disparity of the patch row, and some nearer or farther
    alpha = (road_d[grid.v_s[pi]] + rng.choice([-2.0, 0.0, 3.0], 400)).astype(np.float32)
    ref = hidden_behind_nearer(disp, road_d, grid, pi, pj, alpha, 0.5, 0.5, 0.05)
    got = kernels.hidden_behind_nearer(disp, road_d, grid.v_s.astype(np.int64), grid.u_s.astype(np.int64),
                                       grid.size, 0.5, pi.astype(np.int64), pj.astype(np.int64), alpha, 0.5, 0.05)
    assert np.array_equal(got, ref)
    assert (ref > 0).any() and (ref == 0).any()


def test_detect_grid_compiled_equal_numpy(box):
    gl, gr, disp, cam, _ = box
    cfg = FphtConfig(gamma=16.0)
    a, da = detect_grid(gl, gr, disp, cam, cfg)
    b, db = detect_grid(gl, gr, disp, cam, cfg.model_copy(update={"compiled": False}))
    assert len(a["u"]) > 0 and da == db
    for k in ("u", "width", "v_top", "v_bottom", "n_points"):
        assert np.array_equal(a[k], b[k]), k
    assert np.allclose(a["disparity"], b["disparity"], rtol=1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cluster_labels_compiled_equal_numpy(seed):
    from services.fpht.clusters import label_clusters

    rng = np.random.default_rng(seed)
    points = rng.random((40, 90)) < 0.35
    d = (rng.integers(0, 4, (40, 90)) * 1.2 + 10).astype(np.float32)  # some neighbours join, some do not
    a = label_clusters(points, d, 1.0, 0.05, compiled=True)
    b = label_clusters(points, d, 1.0, 0.05, compiled=False)
    assert np.array_equal(a, b)
    assert 5 < a.max() < points.sum() - 5  # neither all singletons nor one cluster


_SIGNATURES = """
import numba, json
from services.fpht import kernels
from services.uon import stixels
kernels.warm_up(); stixels.warm_up()
def signatures():
    return {mod.__name__ + "." + n: len(f.signatures) for mod in (kernels, stixels) for n, f in vars(mod).items()
            if isinstance(f, numba.core.registry.CPUDispatcher)}
before = signatures()
from services.fpht.config import FphtConfig
from services.fpht.step import fpht_columns
from tests.fpht import scenes
for name in ("box5", "car", "box_near"):
    fpht_columns(*scenes.native_messages(name), FphtConfig())
import numpy as np
from services.uon.stixels import uon_stixels
r = scenes.scene_native("box_near")  # UON's stixels on a heat map as the node makes it (float32)
probs = np.zeros((3,) + r.labels.shape, np.float32)
probs[0] = r.labels == 1
probs[1] = r.instances > 0
probs[2] = 1 - probs[0] - probs[1]
uon_stixels(stixels.argmax3(probs), r.disparity.astype(np.float32), r.camera, 8, probs)
print(json.dumps({k: [before[k], n] for k, n in signatures().items() if n != before[k]}))
"""


def test_warm_up_compiles_every_signature_the_detector_uses():
    """A node warms its kernels up at start (FPHT's and UON's stixel kernels); a kernel first compiled
    on a frame stalls the pipeline for seconds (an int32 argument where the warm-up passed int64 did)."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _SIGNATURES], capture_output=True, text=True, check=True,
                         cwd=str(__import__("pathlib").Path(__file__).resolve().parents[2]))
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {}
