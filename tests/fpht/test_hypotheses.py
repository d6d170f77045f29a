"""The building blocks of the planar hypothesis test, against hand-computed answers."""

import numpy as np
import pytest

from services.common.geometry import horizon_row, road_slant
from services.fpht.clusters import label_clusters
from services.fpht.detector import initial_disparity, prepare_images
from services.fpht.hypotheses import (estimate_noise_sigma, fine_search, left_patches, make_grid, patch_statistics,
                                      phase_stack, refine_minimum)
from tests.fpht import scenes


def test_noise_estimate_of_pure_noise():
    rng = np.random.default_rng(1)
    img = 128 + rng.normal(0, 3.0, (300, 400))
    assert estimate_noise_sigma(img) == pytest.approx(3.0, rel=0.05)


def test_noise_estimate_ignores_smooth_shading():
    v, u = np.mgrid[0:200, 0:300]
    ramp = 0.3 * u + 0.2 * v  # planar intensity: the Laplacian mask cancels it exactly
    assert estimate_noise_sigma(ramp) == pytest.approx(0.0, abs=1e-3)


class TestRefineMinimum:
    def test_exact_on_a_parabola(self):
        x = np.arange(5, dtype=np.float64)
        cost = 3.0 * (x - 2.3) ** 2 + 7.0
        pos, vmin, interior = refine_minimum(cost[None, :])
        assert pos[0] == pytest.approx(2.3, abs=1e-5) and vmin[0] == pytest.approx(7.0, abs=1e-4) and interior[0]

    def test_minimum_at_the_border_is_not_extrapolated(self):
        cost = np.array([[1.0, 2.0, 3.0]])
        pos, vmin, interior = refine_minimum(cost)
        assert pos[0] == 0 and vmin[0] == 1.0 and not interior[0]


class TestClusters:
    def test_disparity_jumps_split_neighbours(self):
        pts = np.array([[1, 1, 1], [0, 1, 0]], bool)
        d = np.array([[10.0, 10.4, 20.0], [0.0, 10.2, 0.0]])
        lab = label_clusters(pts, d, tol_px=1.0, tol_rel=0.0)
        assert lab[0, 0] == lab[0, 1] == lab[1, 1] and lab[0, 2] != lab[0, 0] and lab.max() == 1

    def test_diagonal_neighbours_join(self):
        pts = np.eye(4, dtype=bool)
        assert (label_clusters(pts, np.full((4, 4), 5.0), 0.5, 0.0)[pts] == 0).all()


def _texture(shape, seed=3):
    import cv2

    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 1.2) * 3 - 200


def test_fine_search_recovers_a_sub_pixel_disparity():
    import cv2

    tex = _texture((64, 260))
    true_d = 10.37
    v, u = np.mgrid[0:64, 0:260].astype(np.float32)
    # left(u) = tex(u), right(x) = tex(x + d): the left pixel u is seen at u - d in the right image
    right = cv2.remap(tex, u + true_d, v, cv2.INTER_CUBIC)
    grid = make_grid(64, 260, 0, 8, 8, 8)
    lp = left_patches(tex, grid)
    lc = (lp - lp.mean(axis=(1, 3), keepdims=True)).transpose(0, 2, 1, 3).reshape(-1, 8, 8)
    vs = np.repeat(grid.v_s, len(grid.u_s))
    us = np.tile(grid.u_s, len(grid.v_s))
    keep = (us > 20) & (us < 230)
    start = np.full(keep.sum(), 10.2, np.float32)  # the first stage's estimate, 0.17 px off
    a, ssd = fine_search(phase_stack(right, 0), lc[keep], (lc[keep] ** 2).sum(axis=(1, 2)), vs[keep], us[keep],
                         start, 0.0, step=0.25, half=2)
    assert np.median(np.abs(a - true_d)) < 0.05
    assert np.median(ssd) < 0.01 * np.median((lc[keep] ** 2).sum(axis=(1, 2)))  # the shifted copy fits


class TestGainOffsetInvariance:
    def test_statistic_is_unchanged_by_right_gain_and_offset(self):
        r = scenes.scene("box")
        disp, cam = scenes.sgm("box")
        gl, gr = prepare_images(r.left, r.right, disp.shape)
        grid = make_grid(*disp.shape, horizon_row(cam) + 2, 8, 4, 4)
        a0 = initial_disparity(disp, grid, cam, 0.3)
        kw = dict(radius=2, presmooth_sigma=1.0, model_sigma_px=0.2, refine_above=4.0)
        base = patch_statistics(gl, gr, grid, a0, road_slant(cam), **kw)
        changed = patch_statistics(gl, 1.35 * gr - 23.0, grid, a0, road_slant(cam), **kw)
        assert np.array_equal(base.valid, changed.valid)
        # equal up to float32 rounding (T is compared with gamma = 8)
        assert np.allclose(changed.t, base.t, rtol=1e-2, atol=0.25)
        assert np.abs(base.t).max() > 50  # the statistic is not trivially zero
        # a change of the geometry is not invisible: shifting the right image moves T
        shifted = patch_statistics(gl, np.roll(gr, 1, axis=1), grid, a0, road_slant(cam), **kw)
        assert not np.allclose(shifted.t, base.t, rtol=1e-2, atol=0.25)


class TestConfig:
    @pytest.mark.parametrize("kw", [dict(stride_u_px=12), dict(min_distance_m=50, max_distance_m=40),
                                    dict(interpolation="nearest"), dict(gamma_threshold=3)])
    def test_bad_configs_are_refused(self, kw):
        from pydantic import ValidationError

        from services.fpht.config import FphtConfig

        with pytest.raises(ValidationError):
            FphtConfig(**kw)


def test_pixels_at_the_end_of_a_bands_range_always_occlude():
    """A far band's SGM reports a nearer car at its last disparity: such pixels hide road (as at
    least that near) even where the rows above are not the car."""
    from services.fpht.visibility import tall_surface_mask

    d = np.full((40, 30), 4.0, np.float32)
    d[30:, 20:] = 12.0  # 10 rows of a surface: nothing at its disparity 0.6 m higher up
    plain = tall_surface_mask(d, fy_over_fb=1.0, max_height_m=1.0)
    assert not plain[30:, 20:].any()
    assert tall_surface_mask(d, fy_over_fb=1.0, max_height_m=1.0, near_px=12.0)[30:, 20:].all()


def test_tall_surface_test_reaches_beside_the_stixel():
    """A stixel on the road just left of a car matches the car's disparity (patch fattening); the
    car rises above the columns beside it, not above its own."""
    from services.common.geometry import LAF_CAMERA_2048
    from services.fpht.detector import on_tall_surface

    cam = LAF_CAMERA_2048.scaled(1024)
    d = np.full((cam.height, cam.width), 5.0, np.float32)
    d[:, 508:540] = 20.0  # a car's body from column 508 on, as tall as the image
    args = (np.array([500]), np.array([8]), np.array([400]), np.array([20.0]), d, cam, 0.6, 0.5, 0.02)
    assert not on_tall_surface(*args)[0]
    assert on_tall_surface(*args, reach_px=8)[0]
    assert not on_tall_surface(*args[:4], np.full_like(d, 5.0), *args[5:], reach_px=8)[0]
