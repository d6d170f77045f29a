"""The two Stixel baselines of Table I in the call shape of the in-process pipeline.

:func:`baseline_methods` returns ``name -> fn(left, right, disparity, camera_proc, probs) -> columns``
(see :class:`services.fusion.pipeline.Pipeline`): ``stixels`` (Pfeiffer & Franke, disparity only)
and ``semantic-stixels`` (Schneider et al., disparity + the UON heat map). Both work on the
disparity's grid and return stixel columns at that resolution, like every other detector.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from proto.messages import CameraModel
from services.stixels.config import StixelWorldConfig
from services.stixels.dp import stixel_world


def as_probabilities(probs: np.ndarray) -> np.ndarray:
    """(3, H, W) heat map as float32 probabilities: uint8 (p·255, the wire format) or float in [0, 1]."""
    p = np.asarray(probs)
    if p.dtype == np.uint8:
        return p.astype(np.float32) / 255.0
    if not np.issubdtype(p.dtype, np.floating):
        raise ValueError(f"heat map must be uint8 (p·255) or float, got {p.dtype}")
    return p.astype(np.float32, copy=False)


def baseline_methods(cfg: StixelWorldConfig | None = None) -> dict[str, Callable]:
    """``{"stixels": fn, "semantic-stixels": fn}``, each ``fn(left, right, disparity, camera, probs)``.

    ``left``/``right`` are unused (the Stixel World works on the disparity alone); ``camera`` is
    the rig at the disparity's resolution; ``semantic-stixels`` needs ``probs`` ((3, H, W) on the
    disparity's grid, UON_CLASSES) and raises ValueError without it.
    """
    cfg = cfg or StixelWorldConfig()

    def stixels(left, right, disparity: np.ndarray, camera: CameraModel, probs=None) -> dict[str, np.ndarray]:
        return stixel_world(disparity, camera, cfg)

    def semantic_stixels(left, right, disparity: np.ndarray, camera: CameraModel,
                         probs=None) -> dict[str, np.ndarray]:
        if probs is None:
            raise ValueError("semantic-stixels needs the UON heat map (probs); the pipeline has no UON channel")
        return stixel_world(disparity, camera, cfg, as_probabilities(probs))

    return {"stixels": stixels, "semantic-stixels": semantic_stixels}
