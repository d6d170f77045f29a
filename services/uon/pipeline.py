"""The UON channel on one frame, apart from any transport (used by the node and offline tools).

heat map = network probabilities, either of the whole image at ``input_width`` (``view`` "full") or
of the camera's bands (``view`` "bands": the far band at the camera's own resolution, the near band
downsampled, merged on the input grid); stixels are computed on the heat map's grid from the
argmax and the disparity brought to the same grid, with the own vehicle's pixels (ego mask) made
background, then scaled to the input image's pixels (DESIGN §3: everything published is in input
pixels).
"""

from __future__ import annotations

import dataclasses
import time

import cv2
import numpy as np

from proto.messages import CameraModel
from services.common.ego import mask_on_grid
from services.common.bands import band_layout
from services.common.stixels import scale_columns, select
from services.uon.config import UonConfig
from services.uon.data import to_rgb8
from services.uon.inference import UonModel, probs_at
from services.uon.labels import BACKGROUND
from services.uon.stixels import argmax3, uon_stixels
from services.uon.verify import verified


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
    # scaled before the resize (nearest copies values, so the result is the same): on the smaller grid
    return cv2.resize(d * np.float32(s), (int(shape[1]), int(shape[0])), interpolation=cv2.INTER_NEAREST)


def heatmap_probs(model: UonModel, left: np.ndarray, camera: CameraModel, cfg: UonConfig) -> np.ndarray:
    """UON's (3, h, w) float32 probabilities of one left image (``camera`` is its rig).

    ``cfg.view`` "full": the whole image at ``cfg.input_width`` (the grid is that size).
    ``cfg.view`` "bands": the far band at the camera's own resolution and the near band downsampled
    (:func:`services.common.bands.band_layout`), merged on the input image's grid
    (:func:`banded_probs`); inputs no wider than ``cfg.input_width`` have nothing finer to see
    and take the full view. Either way the temperature ``cfg.temperature`` calibrates the softmax.
    """
    if cfg.view == "bands" and camera.width > cfg.input_width:
        probs = banded_probs(model, left, camera, cfg)
    else:
        probs = model.predict(left, cfg.input_width)
    return calibrate(probs, cfg.temperature)


def calibrate(probs: np.ndarray, temperature: float) -> np.ndarray:
    """Temperature-scaled softmax from softmax probabilities: softmax(log p / T) (T = 1: unchanged)."""
    if temperature == 1.0:
        return probs
    logits = np.log(np.maximum(probs, 1e-7)) / np.float32(temperature)
    logits -= logits.max(axis=0, keepdims=True)
    e = np.exp(logits)
    return (e / e.sum(axis=0, keepdims=True)).astype(np.float32)


def _band_probs(model: UonModel, left: np.ndarray, v0: int, v1: int, scale: float, out: np.ndarray) -> None:
    """Network probabilities of rows [v0, v1) of ``left`` processed at ``scale``, written into ``out``
    (3, v1 - v0, W) on the input grid (one bilinear resize per class, straight into place)."""
    rows = left[v0:v1]
    h, w = rows.shape[:2]
    ph, pw = max(16, int(round(h * scale))), max(16, int(round(w * scale)))
    if (ph, pw) != (h, w):
        rows = cv2.resize(rows, (pw, ph), interpolation=cv2.INTER_AREA)
    probs = model.run(rows.transpose(2, 0, 1)[None].astype(np.float32))[0]
    if probs.shape[1:] == (h, w):
        out[:] = probs
        return
    for c in range(probs.shape[0]):
        cv2.resize(probs[c], (w, h), dst=out[c], interpolation=cv2.INTER_LINEAR)


def banded_probs(model: UonModel, left: np.ndarray, camera: CameraModel, cfg: UonConfig) -> np.ndarray:
    """Far band at ``cfg.far_scale``, near band at ``cfg.near_scale``, merged on the input grid.

    Rows above the far band (more than the margin above the horizon: nothing on the road is seen
    there) are background. Where the bands overlap, the far band's rows above the split row are
    the far band's (its obstacles are small), the rest fade linearly into the near band over the
    overlap below the split row (an obstacle straddling the split sees both).
    """
    img = to_rgb8(left)
    H, W = img.shape[:2]
    if (camera.width, camera.height) != (W, H):
        raise ValueError(f"camera is for {camera.width}x{camera.height}, image is {W}x{H}")
    b = band_layout(camera, cfg.split_m, far_scale=cfg.far_scale, near_scale=cfg.near_scale)
    # zeros, not empty: the far band's rows above the near band are blended as 0 · near + 1 · far,
    # and 0 · (uninitialised NaN) would be NaN
    out = np.zeros((3, H, W), np.float32)
    out[BACKGROUND, : b.far.v0] = 1.0
    _band_probs(model, img, b.near.v0, b.near.v1, b.near.scale, out[:, b.near.v0:])
    far = np.empty((3, b.far.rows, W), np.float32)
    _band_probs(model, img, b.far.v0, b.far.v1, b.far.scale, far)
    rows = np.arange(b.far.v0, b.far.v1)
    # weight of the far band: 1 above the split, fading to 0 at the far band's end
    wf = np.clip((b.far.v1 - rows) / max(1, b.far.v1 - b.split_row), 0, 1).astype(np.float32)
    wf[rows < b.near.v0] = 1.0
    seg = out[:, b.far.v0:b.far.v1]
    seg *= (1 - wf)[None, :, None]
    seg += far * wf[None, :, None]
    return out


def stixels_from_probs(probs: np.ndarray, camera: CameraModel, cfg: UonConfig,
                       disparity: np.ndarray | None = None,
                       ego_cells: np.ndarray | None = None) -> tuple[dict[str, np.ndarray], CameraModel]:
    """UON stixels of a heat map at processing size, returned in input image pixels.

    Args:
        probs: (3, h, w) float probabilities at processing size.
        camera: the rig at the input image's size.
        cfg: stixel width (at processing size), obstacle fraction, minimum rows.
        disparity: (Hd, Wd) px at any resolution, or None (stixels without distance).
        ego_cells: the frame's own-vehicle cells (``StereoFrame.ego_mask``), made background.
    Returns:
        (columns in input pixels, camera at processing size)
    """
    h, w = probs.shape[1:]
    cam_p = camera.scaled(w)
    disp = disparity_on_grid(disparity, (h, w)) if disparity is not None else None
    if ego_cells is not None:
        probs = without_ego(probs, mask_on_grid(ego_cells, camera.width, camera.height, (h, w)))
    cols = stixels_on_grid(probs, disp, cam_p, cfg)
    return scale_columns(cols, camera.width / w), cam_p


def stixels_on_grid(probs: np.ndarray, disparity: np.ndarray | None, camera: CameraModel,
                    cfg: UonConfig) -> dict[str, np.ndarray]:
    """UON stixels on the grid of ``probs``, every setting from ``cfg``.

    ``cfg.stixel_width`` and ``cfg.min_rows`` are given at ``cfg.input_width``; they are carried to
    this grid's width (a banded heat map on a 2048 px grid gets 8 px stixels for the default 4).
    ``camera`` is the rig at this grid. Output stays in this grid's pixels.
    """
    s = probs.shape[2] / cfg.input_width
    return uon_stixels(argmax3(probs), disparity, camera, grid_stixel_width(cfg, probs.shape[2]), probs,
                       obstacle_fraction=cfg.obstacle_fraction, min_rows=max(1, int(round(cfg.min_rows * s))),
                       min_confidence=cfg.min_confidence, upright_penalty_px2=cfg.upright_penalty_px2)


def check_stixels(cols: dict, left: np.ndarray, right: np.ndarray, camera: CameraModel,
                  cfg: UonConfig) -> tuple[dict, int]:
    """UON stixels (input pixels) that pass the geometric check of ``cfg``, and how many failed it."""
    return verified(cols, left, right, camera, min_t=cfg.verify_min_t, search_px=cfg.verify_search_px,
                    model_error_px=cfg.verify_model_error_px)


def placed_stixels(cols: dict, cfg: UonConfig) -> tuple[dict, int]:
    """UON stixels (with a disparity) that have a distance, and how many had none: with
    ``cfg.require_disparity`` a stixel whose box holds no valid SGM pixel cannot be placed on the road."""
    if not cfg.require_disparity:
        return cols, 0
    placed = np.asarray(cols["disparity"]) > 0
    return select(cols, placed), int((~placed).sum())


def grid_stixel_width(cfg: UonConfig, grid_width: int) -> int:
    """UON stixel width (px) on a heat-map grid ``grid_width`` wide (``cfg.stixel_width`` is at input_width)."""
    return max(1, int(round(cfg.stixel_width * grid_width / cfg.input_width)))


def without_ego(probs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Probabilities with the own vehicle's pixels (bool, on the grid of ``probs``) made background
    (its hood is never an obstacle)."""
    out = probs.copy()
    out[:, mask] = 0.0
    out[BACKGROUND, mask] = 1.0
    return out


@dataclasses.dataclass
class UonStixels:
    """UON stixels of one heat map (input pixels) and what the rules after the heat map dropped."""
    columns: dict[str, np.ndarray]
    camera: CameraModel  # the rig at processing size
    failed_check: int  # dropped by the geometric check
    unplaced: int  # dropped for want of any valid disparity in the box (require_disparity)


def uon_stixels_of(probs: np.ndarray, camera: CameraModel, cfg: UonConfig, left: np.ndarray,
                   right: np.ndarray | None = None, disparity: np.ndarray | None = None,
                   ego_cells: np.ndarray | None = None) -> UonStixels:
    """Every rule from heat map to published UON stixels, in the order the uon service applies them:
    stixels of the heat map, the geometric check (with the right image), then, with a disparity,
    only stixels that can be placed on the road. The service and the evaluations share this path."""
    cols, cam_p = stixels_from_probs(probs, camera, cfg, disparity, ego_cells)
    failed = unplaced = 0
    if right is not None:
        cols, failed = check_stixels(cols, left, right, camera, cfg)
    if disparity is not None:
        cols, unplaced = placed_stixels(cols, cfg)
    return UonStixels(cols, cam_p, failed, unplaced)


def run_uon(model: UonModel, left: np.ndarray, camera: CameraModel, cfg: UonConfig,
            disparity: np.ndarray | None = None, right: np.ndarray | None = None) -> UonResult:
    """Heat map and stixels of one left image (the whole UON channel, in-process, by the service's
    rules: :func:`uon_stixels_of`)."""
    t0 = time.perf_counter()
    probs = heatmap_probs(model, left, camera, cfg)
    t1 = time.perf_counter()
    st = uon_stixels_of(probs, camera, cfg, left, right, disparity)
    cols, cam_p = st.columns, st.camera
    t2 = time.perf_counter()
    return UonResult(probs, cols, cam_p, (t1 - t0) * 1e3, (t2 - t1) * 1e3)
