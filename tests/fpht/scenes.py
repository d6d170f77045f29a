"""Rendered test scenes for the geometric channel, cached per test session.

Rendered at 1024×512, the processing width: a 20 cm box at 20 m is then 12 px tall, as at the
paper's half resolution. Each render takes a few seconds; every scene is rendered once.
"""

from __future__ import annotations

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
