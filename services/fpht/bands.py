"""FPHT in two bands (services.common.bands): the far band at the input's resolution, the near
band at the disparity's, stixels of both merged in input pixels.

Each band is an image crop with its own camera (the principal point moved by the crop), so the
one-grid detector (:func:`services.fpht.detector.detect_grid`) runs unchanged on it: the patch
grid, the search rows and the SGM initialisation follow the band's resolution. A stixel belongs
to the band that holds its foot row (``Bands.owner``); the other band's copy is dropped.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from proto.messages import CameraModel
from services.common.bands import band_layout, crop_camera
from services.common.geometry import road_disparity
from services.common.stixels import concat, scale_columns, select
from services.fpht.chroma import chroma_pairs
from services.fpht.config import FphtConfig
from services.fpht.detector import Diagnostics, GridTrace, detect_grid, on_tall_surface
from services.stereo.sgm import pair_to_grey, resize_to


def _shift_rows(cols: dict[str, np.ndarray], dv: int) -> dict[str, np.ndarray]:
    out = dict(cols)
    out["v_top"] = (cols["v_top"] + dv).astype(np.int32)
    out["v_bottom"] = (cols["v_bottom"] + dv).astype(np.int32)
    return out


def detect_bands(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, camera: CameraModel,
                 far_disparity: np.ndarray, far_row0: int, input_camera: CameraModel,
                 cfg: FphtConfig | None = None, trace: list[GridTrace] | None = None
                 ) -> tuple[dict[str, np.ndarray], dict[str, Diagnostics]]:
    """FPHT stixels of one pair in input pixels, and the counts of each band (``trace``: a list
    both bands' :class:`~services.fpht.detector.GridTrace` are appended to, far first).

    Args:
        left, right: the input pair, (H, W[, 3]) uint8/uint16, seen by ``input_camera``.
        disparity, camera: SGM at processing resolution and the rig at that resolution.
        far_disparity, far_row0: SGM of input rows far_row0 … at input resolution (the far band).
    """
    cfg = cfg or FphtConfig()
    if left.shape[:2] != (input_camera.height, input_camera.width):
        raise ValueError(f"image size {left.shape[:2]} does not match the input camera's "
                         f"{(input_camera.height, input_camera.width)}")
    far = np.asarray(far_disparity, np.float32)
    if far.ndim != 2 or far.shape[1] != input_camera.width or far_row0 < 0 \
            or far_row0 + far.shape[0] > input_camera.height:
        raise ValueError(f"far_disparity {far.shape} from row {far_row0} does not fit the input "
                         f"{(input_camera.height, input_camera.width)}")
    disparity = np.asarray(disparity, np.float32)
    if disparity.shape != (camera.height, camera.width):
        raise ValueError(f"disparity {disparity.shape} does not match the camera {(camera.height, camera.width)}")
    s = camera.width / input_camera.width
    bands = band_layout(input_camera, cfg.split_m, near_scale=s)
    gl, gr = pair_to_grey(left, right)
    colour = left.ndim == 3 and right.ndim == 3
    # the tall-surface test looks up to 1.6 × max_obstacle_height_m above a stixel: beyond the top of
    # the near band, so it runs once on the merged stixels over the whole processing disparity
    band_cfg = cfg.model_copy(update={"drop_tall_surfaces": False})

    v1 = far_row0 + far.shape[0]
    far_update = {} if cfg.gamma_far is None else {"gamma": cfg.gamma_far}
    if cfg.far_stixel_width_px is not None:
        far_update["stixel_width_px"] = cfg.far_stixel_width_px
    if cfg.far_stride_u_px is not None:
        # the sums of T grow with the patches per pixel: keep the evidence a rule asks for the same
        density = cfg.stride_u_px / cfg.far_stride_u_px
        far_update.update(stride_u_px=cfg.far_stride_u_px, min_cluster_t_sum=cfg.min_cluster_t_sum * density,
                          min_stixel_t_sum=cfg.min_stixel_t_sum * density,
                          tentative_min_stixel_t_sum=cfg.tentative_min_stixel_t_sum * density)
        if cfg.tentative_min_cluster_t_sum is not None:
            far_update["tentative_min_cluster_t_sum"] = cfg.tentative_min_cluster_t_sum * density
    far_cfg = band_cfg.model_copy(update=far_update)
    far_camera = crop_camera(input_camera, far_row0, v1)
    # the far band's SGM range ends near the road's disparity at its last row: nearer surfaces
    # (cars reaching up into its rows) read as that value there
    far_max = float(road_disparity(np.array([v1 - far_row0 - 1]), far_camera)[0]) if cfg.far_range_limit else None
    far_chroma = None
    if colour and cfg.chroma_in("far"):
        far_chroma = chroma_pairs(left[far_row0:v1], right[far_row0:v1], cfg.chroma_axes)
    far_cols, far_diag = detect_grid(gl[far_row0:v1].astype(np.float32), gr[far_row0:v1].astype(np.float32),
                                     far, far_camera, far_cfg, max_disparity=far_max, chroma=far_chroma,
                                     where="far", trace=trace)
    if trace is not None:
        trace[-1] = dataclasses.replace(trace[-1], v_offset=float(far_row0), scale=1.0)
    far_cols = _shift_rows(far_cols, far_row0)
    far_cols = select(far_cols, bands.owner(far_cols["v_bottom"]))

    n0 = int(np.floor(bands.near.v0 * s))
    pl = resize_to(gl, camera.width, camera.height)[n0:].astype(np.float32)
    pr = resize_to(gr, camera.width, camera.height)[n0:].astype(np.float32)
    # one stixel width in input pixels for both bands: the near band's grid is s times coarser
    near_update = {"stixel_width_px": max(int(round(cfg.stixel_width_px * s)), 1)}
    if cfg.near_min_stixel_t_sum is not None:
        near_update["min_stixel_t_sum"] = cfg.near_min_stixel_t_sum
    if cfg.near_min_cluster_points is not None:
        near_update["min_cluster_points"] = cfg.near_min_cluster_points
    near_cfg = band_cfg.model_copy(update=near_update)
    near_chroma = None
    if colour and cfg.chroma_in("near"):
        near_chroma = chroma_pairs(*(resize_to(img, camera.width, camera.height)[n0:] for img in (left, right)),
                                   axes=cfg.chroma_axes)
    near_cols, near_diag = detect_grid(pl, pr, disparity[n0:], crop_camera(camera, n0, camera.height), near_cfg,
                                       chroma=near_chroma, where="near", trace=trace)
    if trace is not None:
        trace[-1] = dataclasses.replace(trace[-1], v_offset=n0 / s, scale=s)
    near_cols = scale_columns(_shift_rows(near_cols, n0), 1.0 / s)
    near_cols = select(near_cols, ~bands.owner(near_cols["v_bottom"]))
    if cfg.drop_tall_surfaces:
        far_cols, near_cols = (_drop_tall(c, disparity, camera, s, cfg) for c in (far_cols, near_cols))
    for diag, cols in ((far_diag, far_cols), (near_diag, near_cols)):  # what each band's output holds
        diag.tentative = int(cols["tentative"].sum())
        diag.stixels = len(cols["u"]) - diag.tentative
    return concat(far_cols, near_cols), {"far": far_diag, "near": near_diag}


def _drop_tall(cols: dict[str, np.ndarray], disparity: np.ndarray, camera: CameraModel, s: float,
               cfg: FphtConfig) -> dict[str, np.ndarray]:
    """Input-pixel stixels without those on surfaces taller than the spec (processing disparity)."""
    p = scale_columns(cols, s)
    w = np.maximum(np.minimum(p["width"], disparity.shape[1] - p["u"]), 1)
    tall = on_tall_surface(p["u"], w, np.minimum(p["v_bottom"], disparity.shape[0] - 1), p["disparity"],
                           disparity, camera, cfg.max_obstacle_height_m, cfg.fit_tol_px, cfg.fit_tol_rel,
                           cfg.tall_surface_reach_px, cfg.compiled, cfg.tall_counts_nearer, cfg.tall_min_valid_share)
    return select(cols, ~tall)
