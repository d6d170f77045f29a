"""Fusion of one joined frame of bus messages (no bus here: the node calls this).

Stixel frames on the bus are in input-image pixels; the disparity and the heat map are at
processing resolution and name the input width. The heat map stays quantised (uint8 p · 255):
the fusion reads it as such, which saves converting the whole map per frame. Candidates are formed (OR) in input pixels and
their cues computed on the grid of the disparity (or, without it, of the heat map), so what is
published keeps the detectors' geometry exactly.

A frame is fused from whatever arrived; each missing part makes its cue neutral and is named in
``missing``. Without any detector output (no heat map and no stixels at all) there is nothing to
fuse and :class:`NothingToFuse` says why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proto import messages as m
from services.common.stixels import FIELDS, concat, firm, make_columns, scale_columns, select, tentative
from services.fusion import core
from services.fusion.config import FusionConfig, corridor_enabled
from services.uon.inference import probs_at

# join part name -> the stream it comes from (the names used in ``missing``)
PARTS = {"disparity": "stereo.disparity", "heatmap": "uon.heatmap", "uon": "uon.stixels", "fpht": "fpht.stixels"}
STREAM_TO_PART = {v: k for k, v in PARTS.items()}
CAMERA_PART = "camera"


class NothingToFuse(Exception):
    """No detector output arrived for a frame; the message is the drop reason."""


def columns_of(frame: m.StixelFrame) -> dict[str, np.ndarray]:
    return make_columns(len(frame), **{k: getattr(frame, k) for k in FIELDS})


def _input_width(parts: dict) -> int | None:
    for name in ("disparity", "heatmap"):
        msg = parts.get(name)
        if msg is not None and msg.input_width > 0:
            return int(msg.input_width)
    cam = parts.get(CAMERA_PART)
    return int(cam.camera.width) if cam is not None else None


def header_of(parts: dict) -> m.Header:
    for name in (CAMERA_PART, *PARTS):
        if name in parts:
            return parts[name].header
    raise ValueError("a joined frame without any message")


@dataclass
class Fused:
    """The fusion of one frame: the published message and what it was made from (input pixels)."""

    message: m.StixelFrame  # producer "fusion", method "prob": the candidates above p_thresh
    candidates_or: dict  # the OR list (paper §III-C) of the firm stixels, before any cue
    candidates: dict  # the OR list and the tentative FPHT stixels UON supports, with p_uon, p_fpht, p_disp
    # and the fused confidence
    in_corridor: np.ndarray  # (n,) bool per candidate: its foot stands on free space (all True without a corridor)
    off_corridor: dict  # candidates above p_thresh whose foot is not on free space (reported apart)


def fuse(parts: dict, missing: list[str], cfg: FusionConfig) -> Fused:
    """Fuse a joined frame; what the fusion node publishes is ``.message``.

    Args:
        parts: join part name (``PARTS`` keys, plus ``"camera"``) → decoded message.
        missing: part names that did not arrive; named by stream in the output's ``missing``.
    """
    if not any(k in parts for k in ("heatmap", "uon", "fpht")):
        raise NothingToFuse("no detector output (uon.heatmap, uon.stixels, fpht.stixels) before the deadline")
    header = header_of(parts)
    empty = make_columns(0)
    uon = columns_of(parts["uon"]) if "uon" in parts else empty
    fpht_all = columns_of(parts["fpht"]) if "fpht" in parts else empty
    fpht = firm(fpht_all)
    cands = core.fuse_or(uon, fpht, cfg)
    probs, disparity, camera, grid_w = _cue_inputs(parts)
    in_w = _input_width(parts) or grid_w
    scale = (in_w / grid_w) if (in_w and grid_w) else 1.0

    def on_grid(cols: dict) -> dict:
        return scale_columns(cols, 1.0 / scale) if scale != 1.0 else cols

    weak = tentative(fpht_all)
    supported = core.supported_tentative(weak, on_grid(weak), cands, probs, cfg)
    scoring = concat(cands, supported)
    grid = on_grid(scoring)
    scored = core.score_candidates(scoring, probs, disparity, camera, cfg, grid_cols=grid, fpht_ran="fpht" in parts)
    in_corridor = np.ones(len(scored["u"]), bool)
    if corridor_enabled(cfg) and probs is not None:
        in_corridor = core.foot_free_share(grid, probs, cfg.corridor_rows) >= cfg.corridor_free_min
    reported = scored["confidence"] >= cfg.p_thresh
    kept = select(scored, reported & in_corridor)
    sw = max((parts[k].stixel_width for k in ("fpht", "uon") if k in parts), default=0)
    valid = header.valid and all(p.header.valid for p in parts.values())
    out_header = m.Header(source=header.source, frame_id=header.frame_id, stamp_ns=header.stamp_ns, valid=valid)
    message = m.StixelFrame.from_columns(out_header, "fusion", sw, kept, method="prob", degraded=bool(missing),
                                         missing=[PARTS[p] for p in missing])
    return Fused(message=message, candidates_or=cands, candidates=scored, in_corridor=in_corridor,
                 off_corridor=select(scored, reported & ~in_corridor))


def _cue_inputs(parts: dict):
    """(probs, disparity, camera, grid width) the cues are computed on: the disparity's grid, or
    without a disparity the heat map's (quantised probabilities are read as they are)."""
    disp_msg, hm_msg = parts.get("disparity"), parts.get("heatmap")
    if disp_msg is not None:
        disparity = np.asarray(disp_msg.disparity, np.float32)
        probs = probs_at(hm_msg.probs, disparity.shape) if hm_msg is not None else None
        return probs, disparity, disp_msg.camera, disparity.shape[1]
    if hm_msg is not None:
        return hm_msg.probs, None, None, hm_msg.probs.shape[2]
    return None, None, None, None
