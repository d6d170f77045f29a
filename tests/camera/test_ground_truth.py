"""Labels, instance ids and the objects list of a render agree with each other and with the scene."""

from __future__ import annotations

import numpy as np
import pytest

from services.camera.laf import obstacle_ground_truth
from services.camera.synth.render import render
from services.camera.synth.scene import SHAPE_CLASS, ObstacleSpec, random_scene, simple_scene
from services.camera.synth.scene import random_camera
from services.common.geometry import LAF_CAMERA_2048

CAM = LAF_CAMERA_2048.scaled(512)


def _check_consistent(r):
    obstacle = r.labels >= 2
    np.testing.assert_array_equal(obstacle, r.instances > 0)
    np.testing.assert_array_equal(r.labels[obstacle], r.instances[obstacle] // 1000)
    ids = sorted(int(i) for i in np.unique(r.instances[r.instances > 0]))
    assert sorted(o["instance_id"] for o in r.objects) == ids
    for o in r.objects:
        m = r.instances == o["instance_id"]
        vs, us = np.nonzero(m)
        assert o["pixels"] == m.sum()
        assert o["bbox"] == [us.min(), vs.min(), us.max(), vs.max()]
        assert o["height_px"] == vs.max() - vs.min() + 1
        assert o["class_id"] == SHAPE_CLASS[o["shape"]] == o["instance_id"] // 1000


class TestLabels:
    def test_box_on_flat_road(self):
        spec = simple_scene(obstacles=[dict(shape="box", distance_m=20, lateral_m=0.0, width_m=0.4, height_m=0.2,
                                            depth_m=0.3)])
        r = render(spec, CAM, noise_sigma=0.0)
        _check_consistent(r)
        (o,) = r.objects
        assert o["instance_id"] == 2000
        # the median disparity sees the front face, 0.15 m before the box centre
        assert o["gt_distance_m"] == pytest.approx(20 - 0.15, abs=0.25)
        assert o["gt_height_m"] == pytest.approx(0.2, rel=0.25)
        # the box seen from 1.18 m covers its face plus a sliver of its top: about fy·h/Z rows
        assert abs(o["height_px"] - CAM.fy * 0.2 / 19.85) <= 2

    def test_many_shapes_and_distances(self):
        obstacles = [ObstacleSpec(shape, 6 + 9 * i, -1.5 + 0.4 * i, 0.3, 0.25, 0.3, color=(0.1 * i, 0.4, 0.5))
                     for i, shape in enumerate(SHAPE_CLASS)]
        r = render(simple_scene(obstacles=obstacles), CAM, noise_sigma=0.0)
        _check_consistent(r)
        assert len(r.objects) == len(obstacles)
        for o in r.objects:
            assert o["gt_distance_m"] == pytest.approx(o["distance_m"], abs=0.5 + 0.02 * o["distance_m"])

    def test_flat_things_are_free_space(self):
        marks = [dict(kind=k, distance_m=10 + 5 * i, lateral_m=0.0, width_m=0.6, length_m=0.6)
                 for i, k in enumerate(["rect", "manhole", "patch", "wet", "text", "arrow"])]
        spec = simple_scene(markings=marks, shadows=[dict(distance_m=12, lateral_m=-1.0, width_m=1, length_m=1)])
        r = render(spec, CAM, noise_sigma=0.0)
        plain = render(simple_scene(), CAM, noise_sigma=0.0)
        np.testing.assert_array_equal(r.labels, plain.labels)
        np.testing.assert_array_equal(r.disparity, plain.disparity)
        assert (r.instances == 0).all() and r.objects == []
        assert np.abs(r.left.astype(int) - plain.left.astype(int)).sum() > 1000  # they are visible

    def test_cars_and_pedestrians_are_background(self):
        spec = simple_scene(props=[dict(kind="car", distance_m=10, lateral_m=0.0),
                                   dict(kind="pedestrian", distance_m=8, lateral_m=1.0)])
        r = render(spec, CAM, noise_sigma=0.0)
        plain = render(simple_scene(), CAM, noise_sigma=0.0)
        covered = (plain.labels == 1) & (r.labels == 0)
        assert covered.sum() > 2000  # a car 10 m ahead hides a lot of road
        assert (r.instances == 0).all()

    def test_occluded_obstacle_is_not_listed(self):
        spec = simple_scene(obstacles=[dict(shape="box", distance_m=25, lateral_m=0.0, width_m=0.3, height_m=0.2,
                                            depth_m=0.3)],
                            props=[dict(kind="car", distance_m=12, lateral_m=0.0)])
        r = render(spec, CAM, noise_sigma=0.0)
        assert r.objects == [] and (r.labels < 2).all()

    @pytest.mark.parametrize("split,seed", [("train", 0), ("train", 1), ("test", 2)])
    def test_random_scenes(self, split, seed):
        rng = np.random.default_rng(seed)
        cam = random_camera(rng, 256)
        spec = random_scene(rng, split)
        r = render(spec, cam, noise_sigma=1.0, seed=seed)
        _check_consistent(r)
        assert r.left.shape == (128, 256, 3) and r.right.dtype == np.uint8


class TestDerivedTruth:
    def test_median_disparity_rule(self):
        inst = np.zeros((10, 10), np.int32)
        inst[2:5, 3:6] = 3007
        disp = np.zeros((10, 10), np.float32)
        disp[2:5, 3:6] = 10.0
        disp[2, 3] = 50.0  # an outlier does not move the median
        disp[4, 5] = 0.0  # invalid pixels are ignored
        (g,) = obstacle_ground_truth(inst, disp, CAM)
        assert (g.instance_id, g.class_id, g.pixels, g.bbox, g.height_px) == (3007, 3, 9, (3, 2, 5, 4), 3)
        assert g.distance_m == pytest.approx(CAM.fx * CAM.baseline_m / 10.0)
        assert g.height_m == pytest.approx(3 * g.distance_m / CAM.fy)

    def test_without_disparity(self):
        inst = np.zeros((4, 4), np.int32)
        inst[1, 1] = 2000
        (g,) = obstacle_ground_truth(inst, None, CAM)
        assert np.isnan(g.distance_m) and g.pixels == 1
