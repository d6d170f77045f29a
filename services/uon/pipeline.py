"""The UON channel on one frame, apart from any transport (used by the node and offline tools).

heat map = network probabilities at the processing size (``input_width``); stixels are computed on
that grid from the argmax and the disparity brought to the same grid, then scaled to the input
image's pixels (DESIGN §3: everything published is in input pixels).
"""

from __future__ import annotations

import dataclasses
import time

import cv2
import numpy as np

from proto.messages import CameraModel
from services.common.stixels import scale_columns
from services.uon.config import UonConfig
from services.uon.inference import UonModel
from services.uon.stixels import argmax3, uon_stixels


@dataclasses.dataclass
class UonResult:
    probs: np.ndarray  # (3, h, w) float32 at processing size
    columns: dict[str, np.ndarray]  # stixels in input image pixels
    camera: CameraModel  # the rig at processing size
    infer_ms: float
    stixel_ms: float


def disparity_on_grid(disparity: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(Hd, Wd) disparity in px of its own width -> (h, w) float32 in px of width w.

    Nearest-neighbour resampling (no mixing of invalid zeros with valid values); disparity values
    scale with the image width.
    """
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got {d.shape}")
    if d.shape == tuple(shape):
        return d
    s = shape[1] / d.shape[1]
    out = cv2.resize(d, (int(shape[1]), int(shape[0])), interpolation=cv2.INTER_NEAREST)
    return out * np.float32(s)


def heatmap_probs(model: UonModel, left: np.ndarray, camera: CameraModel, cfg: UonConfig) -> np.ndarray:
    """UON's (3, h, w) float32 probabilities of one left image (``camera`` is its rig) at the
    processing size ``cfg.input_width``."""
    return model.predict(left, cfg.input_width)


def stixels_from_probs(probs: np.ndarray, camera: CameraModel, cfg: UonConfig,
                       disparity: np.ndarray | None = None) -> tuple[dict[str, np.ndarray], CameraModel]:
    """UON stixels of a heat map at processing size, returned in input image pixels.

    Args:
        probs: (3, h, w) float probabilities at processing size.
        camera: the rig at the input image's size.
        cfg: stixel width (at processing size), obstacle fraction, minimum rows.
        disparity: (Hd, Wd) px at any resolution, or None (stixels without distance).
    Returns:
        (columns in input pixels, camera at processing size)
    """
    h, w = probs.shape[1:]
    cam_p = camera.scaled(w)
    disp = disparity_on_grid(disparity, (h, w)) if disparity is not None else None
    argmax = argmax3(probs)
    cols = uon_stixels(argmax, disp, cam_p, cfg.stixel_width, probs,
                       obstacle_fraction=cfg.obstacle_fraction, min_rows=cfg.min_rows,
                       min_confidence=cfg.min_confidence)
    return scale_columns(cols, camera.width / w), cam_p


def run_uon(model: UonModel, left: np.ndarray, camera: CameraModel, cfg: UonConfig,
            disparity: np.ndarray | None = None) -> UonResult:
    """Heat map and stixels of one left image (the whole UON channel, in-process)."""
    t0 = time.perf_counter()
    probs = heatmap_probs(model, left, camera, cfg)
    t1 = time.perf_counter()
    cols, cam_p = stixels_from_probs(probs, camera, cfg, disparity)
    t2 = time.perf_counter()
    return UonResult(probs, cols, cam_p, (t1 - t0) * 1e3, (t2 - t1) * 1e3)
