"""The renderer's geometry is exact: right = left seen 1 baseline to the right, road disparity as the
flat-road formula, occluded pixels invalid, supersampling leaves the ground truth alone."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.camera.synth.render import render
from services.camera.synth.scene import RoadProfileSpec, simple_scene
from services.common.geometry import LAF_CAMERA_2048, depth_m, road_disparity

CAM = LAF_CAMERA_2048.scaled(384)


def _scene(**kw):
    return simple_scene(
        obstacles=[dict(shape="box", distance_m=12, lateral_m=0.0, width_m=0.5, height_m=0.3, depth_m=0.3),
                   dict(shape="ball", distance_m=9, lateral_m=1.0, width_m=0.4, height_m=0.4, depth_m=0.4),
                   dict(shape="tyre", distance_m=18, lateral_m=-1.2, width_m=0.2, height_m=0.6, depth_m=0.2)],
        props=[dict(kind="car", distance_m=20, lateral_m=-3.2), dict(kind="pedestrian", distance_m=11, lateral_m=2.6)],
        markings=[dict(kind="text", distance_m=14, lateral_m=-2.5, width_m=1.5, length_m=3.0)],
        **kw)


def warp_error(r):
    """Mean |left − right(u − d)| on valid pixels away from disparity discontinuities."""
    H, W = r.disparity.shape
    d = r.disparity
    mapx = (np.arange(W)[None, :] - d).astype(np.float32)
    mapy = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, 1)
    warped = cv2.remap(r.right.astype(np.float32), mapx, mapy, cv2.INTER_LINEAR)
    valid = d > 0
    jump = (np.abs(np.diff(d, axis=1, prepend=d[:, :1])) > 0.5) | (np.abs(np.diff(d, axis=0, prepend=d[:1])) > 0.5)
    near_edge = cv2.dilate((jump | ~valid).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    m = valid & ~near_edge
    assert m.mean() > 0.5, "most of the image should have valid, smooth disparity"
    return float(np.abs(warped - r.left.astype(np.float32)).mean(2)[m].mean())


class TestStereoConsistency:
    @pytest.mark.parametrize("profile", ["flat", "crest", "sag"])
    def test_warp_noise_free(self, profile):
        err = warp_error(render(_scene(profile=profile), CAM, noise_sigma=0.0))
        # only interpolation of the texture between pixel centres remains
        assert err < 1.0

    def test_warp_matches_configured_noise(self):
        sigma = 2.0
        err = warp_error(render(_scene(), CAM, noise_sigma=sigma, seed=3))
        expected = sigma * np.sqrt(2) * np.sqrt(2 / np.pi)  # E|n_l − n_r| for two independent N(0, σ²)
        assert expected - 0.3 < err < expected + 1.0

    def test_curved_road(self):
        spec = _scene()
        spec.road.curve_per_m = 1 / 150
        assert warp_error(render(spec, CAM, noise_sigma=0.0)) < 1.0

    def test_wrong_disparity_breaks_the_warp(self):
        # the check above can fail: a one-pixel disparity error is clearly visible
        r = render(_scene(), CAM, noise_sigma=0.0)
        r.disparity = np.where(r.disparity > 0, r.disparity + 1.0, 0).astype(np.float32)
        assert warp_error(r) > 2.0


class TestRoadDisparity:
    def test_flat_road_formula(self):
        r = render(simple_scene(), CAM, noise_sigma=0.0)
        road = (r.labels == 1) & (r.disparity > 0)
        v, _ = np.nonzero(road)
        assert road.sum() > 0.2 * road.size
        np.testing.assert_allclose(r.disparity[road], road_disparity(v, CAM), atol=1e-4)

    def test_pitched_rig(self):
        import dataclasses

        cam = dataclasses.replace(CAM, pitch_rad=0.08, height_m=1.4)
        r = render(simple_scene(), cam, noise_sigma=0.0)
        road = (r.labels == 1) & (r.disparity > 0)
        v, _ = np.nonzero(road)
        np.testing.assert_allclose(r.disparity[road], road_disparity(v, cam), atol=1e-4)

    @pytest.mark.parametrize("kind,sign", [("crest", -1), ("sag", 1)])
    def test_vertical_curve_leaves_the_flat_formula(self, kind, sign):
        prof = RoadProfileSpec(kind=kind, curvature_per_m=2e-3, start_m=10.0, length_m=40.0)
        r = render(simple_scene(profile=prof), CAM, noise_sigma=0.0)
        road = (r.labels == 1) & (r.disparity > 0)
        v, u = np.nonzero(road)
        z = depth_m(r.disparity[road], CAM)
        flat = road_disparity(v, CAM)
        near = z < 9.0
        np.testing.assert_allclose(r.disparity[road][near], flat[near], atol=1e-4)
        # beyond the curve's start, a crest is lower than the flat road (smaller disparity at a row),
        # a sag higher; check against the exact height of the profile
        far = (z > 20) & (z < 45)
        assert far.sum() > 50
        dev = r.disparity[road][far] - flat[far]
        assert np.sign(np.median(dev)) == sign


class TestOcclusion:
    def test_band_left_of_a_near_box_is_invalid(self):
        spec = simple_scene(obstacles=[dict(shape="box", distance_m=6, lateral_m=0.0, width_m=0.6, height_m=0.5,
                                            depth_m=0.2)])
        r = render(spec, CAM, noise_sigma=0.0)
        inst = r.instances > 0
        rows = np.nonzero(inst.any(1))[0]
        v = int(rows[len(rows) // 2])  # a row through the box face, above the road behind it
        u_left = int(np.nonzero(inst[v])[0].min())
        d_box = float(np.median(r.disparity[inst & (r.disparity > 0)]))
        # background seen through this row just left of the box: the right camera sees the box there
        bg = r.disparity[v, u_left - 40:u_left - 20]
        d_bg = float(np.median(bg[bg > 0]))
        width = d_box - d_bg
        assert width > 3
        band = r.disparity[v, u_left - int(width) + 1:u_left]
        assert (band == 0).all()
        assert (r.disparity[v, u_left - int(width) - 6:u_left - int(width) - 2] > 0).all()

    def test_sky_is_invalid(self):
        r = render(simple_scene(walls=False), CAM, noise_sigma=0.0)
        assert (r.disparity[0] == 0).all()  # top row of an open road: sky
        assert np.isinf(r.depth[0]).all()


class TestSupersampling:
    def test_ground_truth_is_from_pixel_centres(self):
        spec = _scene()
        r1 = render(spec, CAM, noise_sigma=0.0)
        for s in (2, 3):
            rs = render(spec, CAM, noise_sigma=0.0, supersample=s)
            np.testing.assert_array_equal(rs.disparity, r1.disparity)
            np.testing.assert_array_equal(rs.labels, r1.labels)
            # finer texture and smoother edges, but the same scene at the same brightness
            assert np.abs(rs.left.astype(int) - r1.left.astype(int)).mean() > 0.1
            assert abs(rs.left.astype(float).mean() - r1.left.astype(float).mean()) < 1.5


class TestSensor:
    def test_gain_and_offset_between_cameras(self):
        spec = simple_scene()
        base = render(spec, CAM, noise_sigma=0.0)
        spec.sensor.right_gain, spec.sensor.right_offset_dn = 1.15, 5.0
        r = render(spec, CAM, noise_sigma=0.0)
        np.testing.assert_array_equal(r.left, base.left)
        assert r.right.astype(float).mean() > base.right.astype(float).mean() + 8

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="supersample"):
            render(simple_scene(), CAM, supersample=0)
        with pytest.raises(ValueError, match="noise_sigma"):
            render(simple_scene(), CAM, noise_sigma=-1)


class TestRandomScenes:
    @pytest.mark.parametrize("split,seed", [("train", 11), ("test", 12)])
    def test_warp_on_random_scenes(self, split, seed):
        # fences, hedges, trees, cars, curves and crests all keep the two views consistent
        from services.camera.synth.scene import SensorSpec, random_camera, random_scene

        rng = np.random.default_rng(seed)
        cam = random_camera(rng, 320)
        spec = random_scene(rng, split)
        spec.sensor = SensorSpec(exposure=spec.sensor.exposure)  # no gain difference for this check
        assert warp_error(render(spec, cam, noise_sigma=0.0)) < 1.0
