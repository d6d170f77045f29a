"""SGM disparity with OpenCV's StereoSGBM, as a pure function.

OpenCV returns int16 disparities scaled by 16 with ``(min_disparity - 1) * 16`` for invalid pixels;
this module is the one place that convention is handled: everything downstream sees float32
pixels with 0 = invalid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from proto.messages import CameraModel
from services.common.bands import band_layout
from services.common.geometry import horizon_row, road_disparity
from services.stereo.config import StereoConfig

_MODES = {
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


def to_grey(image: np.ndarray, name: str = "image", scale: float | None = None) -> np.ndarray:
    """(H, W) or (H, W, 3) RGB, uint8 or uint16 → (H, W) uint8 grey.

    uint16 images are brought to 8 bits with ``scale`` (grey value × scale); pass the same scale
    for both images of a pair so they stay comparable (see :func:`pair_to_grey`).
    """
    if image.ndim == 3:
        if image.shape[2] != 3:
            raise ValueError(f"{name} must be (H, W) or (H, W, 3), got shape {image.shape}")
        grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    elif image.ndim == 2:
        grey = image
    else:
        raise ValueError(f"{name} must be (H, W) or (H, W, 3), got shape {image.shape}")
    if grey.dtype == np.uint8:
        return np.ascontiguousarray(grey)
    if grey.dtype == np.uint16:
        s = scale if scale is not None else 255.0 / max(float(np.percentile(grey, 99.9)), 1.0)
        return np.clip(grey.astype(np.float32) * s, 0, 255).astype(np.uint8)
    raise ValueError(f"{name} must be uint8 or uint16, got {grey.dtype}")


def pair_to_grey(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both images of a pair to uint8 grey with one common scale (16-bit inputs).

    Either image may already be grey (H, W) (the camera's ``right_grey`` option sends the right one
    so, made by :func:`to_grey`, which leaves a grey uint8 image as it is: the result is the same).
    """
    if left.shape[:2] != right.shape[:2]:
        raise ValueError(f"left {left.shape} and right {right.shape} differ in shape")
    scale = pair_scale(left, right)
    return to_grey(left, "left", scale), to_grey(right, "right", scale)


def pair_scale(left: np.ndarray, right: np.ndarray) -> float | None:
    """The common 16-to-8-bit scale of a pair for :func:`to_grey` (None for 8-bit images)."""
    if left.dtype != right.dtype:
        raise ValueError(f"left {left.dtype} and right {right.dtype} differ in dtype")
    if left.dtype != np.uint16:
        return None
    top = max(float(np.percentile(left, 99.9)), float(np.percentile(right, 99.9)), 1.0)
    return 255.0 / top


def resize_to(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize to (height, width): area averaging when shrinking, bilinear when growing."""
    if image.shape[1] == width and image.shape[0] == height:
        return image
    shrink = width < image.shape[1]
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def prepare_pair(left: np.ndarray, right: np.ndarray, camera: CameraModel,
                 width: int) -> tuple[np.ndarray, np.ndarray, CameraModel]:
    """Grey, resized pair and the camera scaled to it. ``camera`` describes the input images."""
    if left.ndim < 2 or left.shape[:2] != (camera.height, camera.width):
        raise ValueError(f"image size {left.shape[:2]} does not match the camera's "
                         f"{(camera.height, camera.width)} (height, width)")
    gl, gr = pair_to_grey(left, right)
    cam = camera.scaled(width) if width != camera.width else camera
    return resize_to(gl, cam.width, cam.height), resize_to(gr, cam.width, cam.height), cam


def make_matcher(cfg: StereoConfig) -> cv2.StereoSGBM:
    return cv2.StereoSGBM_create(
        minDisparity=cfg.min_disparity, numDisparities=cfg.num_disparities, blockSize=cfg.block_size,
        P1=cfg.p1, P2=cfg.p2, disp12MaxDiff=cfg.disp12_max_diff, preFilterCap=cfg.pre_filter_cap,
        uniquenessRatio=cfg.uniqueness_ratio, speckleWindowSize=cfg.speckle_window_size,
        speckleRange=cfg.speckle_range, mode=_MODES[cfg.mode],
    )


def _raw_to_px(raw: np.ndarray) -> np.ndarray:
    # OpenCV: int16, 4 fractional bits, invalid = (min_disparity - 1) * 16 < min_disparity * 16
    d = raw.astype(np.float32) * (1.0 / 16.0)
    d[d <= 0] = 0.0
    return d


def left_right_check(disp_left: np.ndarray, disp_right: np.ndarray, max_diff_px: float) -> np.ndarray:
    """Invalidate (set 0) left disparities whose right-image match disagrees by more than max_diff_px.

    ``disp_right`` is the disparity of the right image (its match lies at u + d in the left image).
    """
    h, w = disp_left.shape
    u = np.arange(w, dtype=np.float32)[None, :]
    ur = np.rint(u - disp_left).astype(np.int32)
    inside = (ur >= 0) & (disp_left > 0)
    back = np.take_along_axis(disp_right, np.clip(ur, 0, w - 1), axis=1)
    ok = inside & (back > 0) & (np.abs(back - disp_left) <= max_diff_px)
    return np.where(ok, disp_left, 0.0).astype(np.float32)


def first_row(camera: CameraModel, cfg: StereoConfig) -> int:
    """First image row that is matched (0 when the whole image is)."""
    if cfg.rows_from_horizon_margin_px is None:
        return 0
    top = int(np.floor(horizon_row(camera))) - cfg.rows_from_horizon_margin_px
    return int(np.clip(top, 0, max(camera.height - 2 * cfg.block_size, 0)))


def _sgm_rows(left: np.ndarray, right: np.ndarray, v0: int, v1: int, matcher: cv2.StereoSGBM,
              cfg: StereoConfig) -> np.ndarray:
    """SGM of rows v0 … v1 − 1 of a grey pair: (v1 − v0, w) float32 px, 0 = invalid."""
    gl, gr = np.ascontiguousarray(left[v0:v1]), np.ascontiguousarray(right[v0:v1])
    disp = _raw_to_px(matcher.compute(gl, gr))
    if cfg.lr_check:
        # the right image's disparity: match the mirrored pair, then mirror back
        raw_r = matcher.compute(np.ascontiguousarray(gr[:, ::-1]), np.ascontiguousarray(gl[:, ::-1]))
        disp = left_right_check(disp, _raw_to_px(raw_r)[:, ::-1], cfg.lr_max_diff_px)
    return disp


def disparity_grey(left: np.ndarray, right: np.ndarray, camera: CameraModel, cfg: StereoConfig,
                   matcher: cv2.StereoSGBM | None = None, first: int | None = None) -> np.ndarray:
    """SGM on an already grey, resized pair: (h, w) uint8 each → (h, w) float32 px, 0 = invalid.

    Rows above ``first`` (default :func:`first_row`) stay invalid.
    """
    matcher = matcher or make_matcher(cfg)
    v0 = first_row(camera, cfg) if first is None else int(first)
    out = np.zeros(left.shape, np.float32)
    out[v0:] = _sgm_rows(left, right, v0, left.shape[0], matcher, cfg)
    return out


@dataclass(frozen=True)
class BandedDisparity:
    """SGM at processing resolution plus, where the bands apply, the far band at input resolution."""

    disparity: np.ndarray  # (h, w) float32 px at processing resolution, 0 = invalid
    camera: CameraModel  # at processing resolution
    far: np.ndarray | None = None  # (rows, W) float32 input px: input rows far_row0 … far_row0 + rows − 1
    far_row0: int = 0


class Matchers:
    """The StereoSGBM objects of a config: the near band's (or the whole frame's) and one far-band
    matcher per disparity range, built when a camera first needs it."""

    def __init__(self, cfg: StereoConfig) -> None:
        self.cfg = cfg
        self.near = make_matcher(cfg)
        self._far: dict[int, cv2.StereoSGBM] = {}

    @classmethod
    def of(cls, cfg: StereoConfig) -> "Matchers":
        return cls(cfg)

    def far(self, num_disparities: int) -> cv2.StereoSGBM:
        if num_disparities not in self._far:
            self._far[num_disparities] = make_matcher(self.cfg.model_copy(update={"num_disparities": num_disparities}))
        return self._far[num_disparities]


def far_num_disparities(camera: CameraModel, far_v1: int, margin_px: int) -> int:
    """Disparities the far band needs (multiple of 16): the road's at its last row plus a margin.

    Obstacles the far band owns stand on the road above its split row, so their disparity is at
    most the road's there; nearer things reaching into the band belong to the near band.
    """
    need = float(road_disparity(far_v1 - 1, camera)) + margin_px
    return int(max(16, 16 * np.ceil(need / 16.0)))


def uses_bands(camera: CameraModel, cfg: StereoConfig) -> bool:
    """Whether a pair seen by ``camera`` is matched in two bands (input wider than processing)."""
    return cfg.bands and camera.width > cfg.processing_width


def _far_to_processing(far: np.ndarray, far_row0: int, rows: np.ndarray, width: int, s: float) -> np.ndarray:
    """Far-band disparities (input px) sampled at processing rows ``rows`` and ``width`` columns."""
    src_r = np.clip(np.rint((rows + 0.5) / s - 0.5).astype(np.int64) - far_row0, 0, far.shape[0] - 1)
    src_c = np.clip(np.rint((np.arange(width) + 0.5) / s - 0.5).astype(np.int64), 0, far.shape[1] - 1)
    return far[src_r][:, src_c] * np.float32(s)


def stereo_bands(camera: CameraModel, cfg: StereoConfig):
    """The bands stereo matches an input seen by ``camera`` in (services.common.bands): the near
    band from the top of a ``cfg.near_top_m`` surface at ``split_m``."""
    return band_layout(camera, cfg.split_m, near_scale=cfg.processing_width / camera.width,
                       max_height_m=cfg.near_top_m)


def compute_banded(left: np.ndarray, right: np.ndarray, camera: CameraModel, cfg: StereoConfig | None = None,
                   matchers: Matchers | None = None) -> BandedDisparity:
    """SGM where it is needed, at the resolution each band needs (services.common.bands).

    The far band (rows from above the horizon to the road at ``split_m``) is matched at the
    input's resolution over the disparities its road needs (:func:`far_num_disparities`); the
    near band at ``processing_width`` over ``num_disparities``. The processing-resolution disparity holds the near band's values on its
    rows and the far band's (sampled down) above them. Inputs no wider than
    ``processing_width`` (or ``cfg.bands`` off) get one call over the whole frame and no far band.
    """
    cfg = cfg or StereoConfig()
    matchers = matchers or Matchers.of(cfg)
    if not uses_bands(camera, cfg):
        return BandedDisparity(*compute_disparity(left, right, camera, cfg, matchers.near))
    if left.ndim < 2 or left.shape[:2] != (camera.height, camera.width):
        raise ValueError(f"image size {left.shape[:2]} does not match the camera's "
                         f"{(camera.height, camera.width)} (height, width)")
    gl, gr = pair_to_grey(left, right)
    cam = camera.scaled(cfg.processing_width)
    s = cam.width / camera.width
    bands = stereo_bands(camera, cfg)
    nd = far_num_disparities(camera, bands.far.v1, cfg.far_disparity_margin_px)
    far = _sgm_rows(gl, gr, bands.far.v0, bands.far.v1, matchers.far(nd), cfg)
    pl, pr = resize_to(gl, cam.width, cam.height), resize_to(gr, cam.width, cam.height)
    near_v0 = int(np.floor(bands.near.v0 * s))
    disp = disparity_grey(pl, pr, cam, cfg, matchers.near, first=near_v0)
    # above the near band the far band's values, sampled down; the near band keeps its own rows
    # (the tops of near obstacles there lie outside the far band's disparity range)
    top = int(np.ceil(bands.far.v0 * s))
    if near_v0 > top:
        disp[top:near_v0] = _far_to_processing(far, bands.far.v0, np.arange(top, near_v0), cam.width, s)
    return BandedDisparity(disp, cam, far, bands.far.v0)


def compute_disparity(left: np.ndarray, right: np.ndarray, camera: CameraModel,
                      cfg: StereoConfig | None = None,
                      matcher: cv2.StereoSGBM | None = None) -> tuple[np.ndarray, CameraModel]:
    """Disparity of a rectified pair at processing resolution.

    Args:
        left, right: (H, W, 3) RGB or (H, W) grey, uint8 or uint16; ``camera`` is their rig.
        cfg: SGM settings; the pair is resized to ``cfg.processing_width``.
        matcher: a StereoSGBM made by :func:`make_matcher` from ``cfg`` (reused by the node).

    Returns:
        (h, w) float32 disparity in px at processing resolution (0 = invalid) and the camera
        scaled to that resolution.
    """
    cfg = cfg or StereoConfig()
    gl, gr, cam = prepare_pair(left, right, camera, cfg.processing_width)
    return disparity_grey(gl, gr, cam, cfg, matcher), cam
