"""Rendered test scenes for the geometric channel, cached per test session.

``scene``: 1024×512, the processing width: a 20 cm box at 20 m is then 12 px tall, as at the
paper's half resolution. ``scene_native``: the Lost and Found rig at its native 2048 px focal
length, seen through a 768×384 window around the lane ahead (a 5 cm box at 20 m is 6–8 px tall),
processed in two bands like a 2048×1024 input. Each render takes a few seconds; every scene is
rendered once.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from services.camera.synth.render import render
from services.camera.synth.scene import simple_scene
from services.common.geometry import LAF_CAMERA_2048

CAMERA = LAF_CAMERA_2048.scaled(1024)
BOX = dict(shape="box", distance_m=20.0, lateral_m=0.0, width_m=0.3, height_m=0.2, depth_m=0.3)
# A painted rectangle and a cast shadow as large *in the image* as the box, at the box's place:
# 0.3 m wide and 3.5 m long cover the box's 17 × 12 px (a 0.3 m long one would be one row tall).
MARK = dict(kind="rect", distance_m=20.0, lateral_m=0.0, width_m=0.3, length_m=3.5)
SHADOW = dict(distance_m=20.0, lateral_m=0.0, width_m=0.3, length_m=3.5)

SPECS = {
    "box": lambda: simple_scene(obstacles=[BOX]),
    "mark": lambda: simple_scene(markings=[MARK]),
    "shadow": lambda: simple_scene(shadows=[SHADOW]),
    "crest": lambda: simple_scene(profile="crest"),
    "flat": lambda: simple_scene(),
    # a 20 cm box at 10 m: in the near band (the bands split at 18 m)
    "box_near": lambda: simple_scene(obstacles=[dict(BOX5, distance_m=10.0, height_m=0.2)]),
    # a 40 cm box, 80 cm wide, at 8 m left of the lane's centre: its left edge hides road from the
    # right camera (the one-grid case of the native "box_near_edge")
    "box_edge_8m": lambda: simple_scene(obstacles=[dict(BOX5, distance_m=8.0, lateral_m=-0.5, width_m=0.8,
                                                        height_m=0.4)]),
}


@functools.lru_cache(maxsize=None)
def scene(name: str):
    return render(SPECS[name](), CAMERA, noise_sigma=1.0, seed=0)


@functools.lru_cache(maxsize=None)
def sgm(name: str):
    """(disparity, camera) of a scene at the default stereo config."""
    from services.stereo.config import StereoConfig
    from services.stereo.sgm import compute_disparity

    r = scene(name)
    return compute_disparity(r.left, r.right, r.camera, StereoConfig())


def footprint_mask(name: str, shape) -> np.ndarray:
    """Pixels where the scene's marking / shadow lies: the change against the plain road render."""
    plain = scene("flat").left.astype(np.int16)
    other = scene(name).left.astype(np.int16)
    return np.abs(other - plain).max(axis=2) > 6


# ---- the native-resolution scenes (two bands) -------------------------------------------------
# a 768×384 window of the 2048×1024 rig: rows 300 … 683, columns 640 … 1407 (the road ahead)
NATIVE_CAMERA = dataclasses.replace(LAF_CAMERA_2048, u0=LAF_CAMERA_2048.u0 - 640, v0=LAF_CAMERA_2048.v0 - 300,
                                    width=768, height=384)
NATIVE_PROCESSING_WIDTH = 384  # the near band at half the input's resolution, as 1024 for 2048
BOX5 = dict(shape="box", distance_m=20.0, lateral_m=0.0, width_m=0.3, height_m=0.05, depth_m=0.3)
# paint and shadow as large in the image as the 5 cm box (34 × 8 px): 1.2 m long at 20 m
MARK5 = dict(kind="rect", distance_m=20.0, lateral_m=0.0, width_m=0.3, length_m=1.2)
SHADOW5 = dict(distance_m=20.0, lateral_m=0.0, width_m=0.3, length_m=1.2)


def _high_curb():
    """The plain road with a 25 cm right curb: the raised sidewalk hides a strip of road beside it
    from the right camera (about 0.25/1.18 of the road's disparity wide)."""
    spec = simple_scene()
    spec.road.curb_height_m = 0.25
    return spec


NATIVE_SPECS = {
    "box5": lambda: simple_scene(obstacles=[BOX5]),
    "mark5": lambda: simple_scene(markings=[MARK5]),
    "shadow5": lambda: simple_scene(shadows=[SHADOW5]),
    "curb": _high_curb,
    # a parked car at 15 m in the window's right half: it hides a strip of road left of it
    "car": lambda: simple_scene(props=[dict(kind="car", distance_m=15.0, lateral_m=1.2)]),
    "flat": lambda: simple_scene(),
    # a 20 cm box at 10 m: in the near band (the bands split at 18 m)
    "box_near": lambda: simple_scene(obstacles=[dict(BOX5, distance_m=10.0, height_m=0.2)]),
    # a 40 cm box, 80 cm wide, at 11 m left of the lane's centre: its left edge hides a strip of
    # road up to 9 px wide from the right camera, which SGM fattens the box over
    "box_near_edge": lambda: simple_scene(obstacles=[dict(BOX5, distance_m=11.0, lateral_m=-0.5, width_m=0.8,
                                                          height_m=0.4)]),
}


@functools.lru_cache(maxsize=None)
def scene_native(name: str):
    return render(NATIVE_SPECS[name](), NATIVE_CAMERA, noise_sigma=1.0, seed=0)


def native_messages(name: str, **stereo):
    """(StereoFrame, Disparity) of a native scene through the stereo step (two bands)."""
    from proto import messages as m
    from services.stereo.config import StereoConfig
    from services.stereo.step import StereoStep

    r = scene_native(name)
    frame = m.StereoFrame(header=m.Header(source="test", frame_id=0, stamp_ns=0), camera=r.camera,
                          left=r.left, right=r.right)
    return frame, _stereo_step(tuple(sorted(stereo.items())))(frame)


@functools.lru_cache(maxsize=None)
def _stereo_step(items):
    from services.stereo.config import StereoConfig
    from services.stereo.step import StereoStep

    return StereoStep(StereoConfig(processing_width=NATIVE_PROCESSING_WIDTH, **dict(items)))
