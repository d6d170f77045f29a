"""The tall-surface test on disparity maps with known answers: a stixel SGM sees rising higher than
the spec is a car, a wall or a post; with ``nearer`` a stixel beneath a nearer surface (a car's
body above its sill or wheel) is too."""

import numpy as np

from services.common.geometry import LAF_CAMERA_2048, road_disparity
from services.fpht.detector import on_tall_surface

CAM = LAF_CAMERA_2048.scaled(1024)


def _road():
    rows = np.arange(CAM.height)
    d = np.maximum(road_disparity(rows, CAM), 0.0).astype(np.float32)
    return np.repeat(d[:, None], CAM.width, axis=1)


def _rows_of(height_m, d):
    return height_m * d * CAM.fy / (CAM.fx * CAM.baseline_m)


def _judge(disp, u, v_bot, d, nearer):
    return bool(on_tall_surface(np.array([u]), np.array([4]), np.array([v_bot]), np.array([d], np.float32), disp,
                                CAM, 0.6, 0.5, 0.02, reach_px=0, compiled=True, nearer=nearer)[0])


def test_a_stixel_beneath_a_nearer_body_is_tall_only_with_nearer():
    disp = _road()
    foot = 330
    d_car = float(disp[foot, 0])  # the car's body stands at the road's disparity of row 330
    top, low = int(foot - _rows_of(1.5, d_car)), int(foot - _rows_of(0.3, d_car))
    disp[top:low, 500:560] = d_car  # the body, 0.3 … 1.5 m above the road; below it the road
    # a stixel under the body, its points on something farther than the body (the road beneath, a
    # receding side): SGM never sees its own disparity up there, only the nearer body
    d_under = d_car - 3.0
    assert not _judge(disp, 520, foot, d_under, nearer=False)
    assert _judge(disp, 520, foot, d_under, nearer=True)


def test_cargo_on_open_road_is_not_tall_either_way():
    disp = _road()
    foot = 330
    d = float(disp[foot, 0])
    disp[int(foot - _rows_of(0.3, d)):foot + 1, 300:320] = d  # a 30 cm box; above it the road behind
    for nearer in (False, True):
        assert not _judge(disp, 304, foot, d, nearer)
    # and a wall is tall either way
    disp[int(foot - _rows_of(2.0, d)):foot + 1, 700:760] = d
    for nearer in (False, True):
        assert _judge(disp, 720, foot, d, nearer)
