"""Pasted obstacles: the image height the camera model predicts, and labels that match the pixels."""

from __future__ import annotations

import numpy as np
import pytest

from services.common.bands import road_row
from services.common.geometry import camera_to_road, pixel_ray
from services.uon.composite import PASTED_ID0, PasteOptions, depth_map, paste_obstacles, paste_one
from services.uon.labels import OBSTACLE
from tests.uon.flat_road import CAM, road_frame


def _top_row_by_ray_casting(v_foot_edge, u, depth, height_m, cam):
    """First row whose ray passes below ``height_m`` at the obstacle's forward distance (independent of the
    compositor: rays from services.common.geometry)."""
    foot = camera_to_road(pixel_ray(u, v_foot_edge, cam) * depth, cam)
    rows = np.arange(0, int(v_foot_edge) + 1, dtype=np.float64)
    rays = camera_to_road(pixel_ray(np.full_like(rows, u), rows, cam), cam)  # road-frame points at camera depth 1
    origin = camera_to_road(np.zeros(3), cam)
    t = (foot[2] - origin[2]) / (rays[:, 2] - origin[2])  # scale that reaches the obstacle's forward distance
    heights = origin[1] + t * (rays[:, 1] - origin[1])
    return float(np.interp(foot[1] + height_m, heights[::-1], rows[::-1]))


@pytest.mark.parametrize("distance_m,height_m", [(8.0, 0.5), (20.0, 0.3), (45.0, 0.15), (90.0, 0.35)])
def test_pasted_obstacle_has_the_image_height_the_camera_predicts(distance_m, height_m):
    image, classes, inst, depth = road_frame()
    v = int(np.floor(road_row(distance_m, CAM)))
    u = 500
    rng = np.random.default_rng(int(distance_m))
    p = paste_one(rng, image, classes, inst, depth, CAM, PASTED_ID0, at=(v, u), height_m=height_m, noise=0.0)
    assert p is not None
    assert p.distance_m == pytest.approx(float(depth[v, u]))
    rows = np.nonzero((inst == PASTED_ID0).any(axis=1))[0]
    # camera convention: pixel centres at integer rows, so row v's bottom edge is v + 0.5
    expected_top = _top_row_by_ray_casting(v + 0.5, u, float(depth[v, u]), height_m, CAM)
    expected_px = (v + 0.5) - expected_top
    assert abs(len(rows) - expected_px) <= 1.0, (len(rows), expected_px)
    assert rows[-1] in (v, v - 1)  # the foot stands on the chosen road row
    assert abs((p.v_foot - p.v_top) - expected_px) < 0.25


def test_labels_match_the_pasted_pixels():
    image, classes, inst, depth = road_frame()
    before = image.copy()
    rng = np.random.default_rng(4)
    pasted = paste_obstacles(rng, image, classes, inst, depth, CAM, PasteOptions(per_crop=6.0))
    assert pasted
    changed = np.abs(image - before).max(axis=2) > 1.0
    for p in pasted:
        mine = inst == p.instance_id
        assert (classes[mine] == OBSTACLE).all()
        # every labelled pixel was painted, and obstacles only ever cover road pixels at their foot
        assert changed[mine].mean() > 0.9
        assert 5.0 <= p.distance_m <= 110.0 and 0.05 <= p.height_m <= 0.6
    labelled = inst >= PASTED_ID0
    assert (classes[~labelled] != OBSTACLE).all()
    # pixels painted but not labelled (anti-aliased rims, the contact shadow) lie next to a paste
    near = np.zeros_like(labelled)
    for p in pasted:
        h = p.v_foot - p.v_top
        near[max(0, int(p.v_top) - 2): int(p.v_foot + 0.3 * h) + 4,
             max(0, int(p.u - p.width_px) - 3): int(p.u + p.width_px) + 4] = True
    assert not (changed & ~near).any()


def test_each_call_draws_new_obstacles():
    a = road_frame()
    b = road_frame()
    rng = np.random.default_rng(0)
    pa = paste_obstacles(rng, *a, CAM, PasteOptions(per_crop=3.0))
    pb = paste_obstacles(rng, *b, CAM, PasteOptions(per_crop=3.0))
    assert [p.v_foot for p in pa] != [p.v_foot for p in pb]


def test_bad_input_is_refused():
    image, classes, inst, depth = road_frame()
    with pytest.raises(ValueError, match="float32"):
        paste_obstacles(np.random.default_rng(0), image.astype(np.uint8), classes, inst, depth, CAM)
    with pytest.raises(ValueError, match="does not match"):
        depth_map(CAM, (10, 10), np.zeros((5, 5), np.float32))
