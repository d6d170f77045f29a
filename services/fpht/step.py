"""The FPHT step: a stereo frame and its disparity message in, FPHT stixels (input pixels) out.

Called by the fpht node and, the same way, by the offline pipeline of ``eval`` / ``detect``.
A disparity message with a far band (``far_disparity``) is tested in two bands
(services.fpht.bands); one without is tested on its own grid and scaled to input pixels.
"""

from __future__ import annotations

import dataclasses
import time

from proto import messages as m
from services.common.ego import on_ego
from services.common.stixels import scale_columns, select
from services.fpht.bands import detect_bands
from services.fpht.config import FphtConfig
from services.fpht.detector import Diagnostics, GridTrace, detect_grid, one_grid_chroma, prepare_images


def grey_only(frame: m.StereoFrame, disp: m.Disparity, cfg: FphtConfig) -> bool:
    """Whether ``cfg.chroma`` asks for the chroma channels on this frame but an image came grey
    (the camera's right_grey): the test then runs on grey alone."""
    wanted = cfg.chroma_in("far") if disp.far_disparity is not None else cfg.chroma_in("grid")
    return wanted and not (frame.left.ndim == 3 and frame.right.ndim == 3)


def fpht_columns(frame: m.StereoFrame, disp: m.Disparity, cfg: FphtConfig,
                 trace: list[GridTrace] | None = None) -> tuple[dict, dict[str, Diagnostics]]:
    """Stixel columns in input pixels and the detector's counts per band ("far", "near" or "all");
    ``trace`` collects each grid's :class:`~services.fpht.detector.GridTrace` (services.fpht.trace)."""
    if disp.far_disparity is not None:
        cols, diag = detect_bands(frame.left, frame.right, disp.disparity, disp.camera, disp.far_disparity,
                                  disp.far_row0, frame.camera, cfg, trace)
        diag["far"].grey_input = int(grey_only(frame, disp, cfg))
        return cols, diag
    d = disp.disparity.astype("float32")
    if d.shape != (disp.camera.height, disp.camera.width):
        raise ValueError(f"disparity {d.shape} does not match its camera {(disp.camera.height, disp.camera.width)}")
    grey = grey_only(frame, disp, cfg)
    cols, diag = detect_grid(*prepare_images(frame.left, frame.right, d.shape), d, disp.camera, cfg,
                             chroma=one_grid_chroma(frame.left, frame.right, d.shape, cfg), trace=trace)
    if trace is not None:
        trace[-1] = dataclasses.replace(trace[-1], scale=disp.camera.width / frame.camera.width)
    diag.grey_input = int(grey)
    return scale_columns(cols, frame.camera.width / disp.camera.width), {"all": diag}


def fpht_step(frame: m.StereoFrame, disp: m.Disparity, cfg: FphtConfig) -> m.StixelFrame:
    t0 = time.perf_counter()
    cols, _ = fpht_columns(frame, disp, cfg)
    if frame.ego_mask is not None:  # the own vehicle is never an obstacle (services.common.ego)
        cols = select(cols, ~on_ego(cols, frame.ego_mask, frame.camera.width, frame.camera.height))
    # in two bands the stixel width is in input pixels (services.fpht.bands); on one grid in its pixels
    sx = 1.0 if disp.far_disparity is not None else frame.camera.width / disp.camera.width
    stixel_width = max(int(round(cfg.stixel_width_px * sx)), 1)
    return m.StixelFrame.from_columns(frame.header, "fpht", stixel_width, cols,
                                      method="fpht", compute_ms=(time.perf_counter() - t0) * 1e3)
