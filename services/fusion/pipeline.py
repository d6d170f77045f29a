"""The running system's steps replayed in one process, frame by frame (used by `detect` and `eval`).

Each service's node calls one pure step (message in → message out); this module calls the same
steps in the order the bus connects them: camera frame → stereo → disparity; frame → UON heat map;
heat map + disparity → UON stixels; frame + disparity → FPHT stixels; all of them → fusion. The
messages produced are those the nodes publish, so the numbers of the evaluation are the numbers
of the running system (tests/system/test_one_path.py compares the two over a real bus).

Methods (names as in the evaluation), all in input-image pixels: ``fpht`` and ``uon`` (the
channels' stixel messages), ``fusion-and``, ``fusion-or`` and ``fusion-prob`` (the fused message);
``candidates`` holds every Fusion-Prob candidate with its confidence (for threshold sweeps).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from proto import messages as m
from services.common.stixels import firm, make_columns, scale_columns
from services.fusion import core
from services.fusion.config import PAPER_FUSION, FusionConfig
from services.fusion.frame import CAMERA_PART, Fused, columns_of, fuse
from services.uon.inference import dequantise, probs_at

METHODS = ("fpht", "uon", "fusion-and", "fusion-or", "fusion-prob")
# Fusion-Prob with the paper's fusion settings, fused from the same channel messages as the defaults
PROB_VARIANTS = {"fusion-prob-paper": PAPER_FUSION}
OFFLINE_SOURCE = "offline"  # header source of a pair given without a camera frame (detect)


@dataclass
class PipelineResult:
    disparity: m.Disparity
    heatmap: m.HeatMap | None
    stixels: dict[str, m.StixelFrame]  # "uon", "fpht", "fusion": the messages the nodes publish
    fused: Fused
    methods: dict[str, dict]  # method → stixel columns in input pixels
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def candidates(self) -> dict:
        """Every Fusion-Prob candidate with its cues and confidence, input pixels."""
        return self.fused.candidates

    def obstacle_score(self) -> np.ndarray | None:
        """UON's p(obstacle) as published (the heat map's grid), float32, or None without UON."""
        return None if self.heatmap is None else dequantise(self.heatmap.probs[1])


class Pipeline:
    """The steps, built once, and :meth:`run_frame` per camera frame.

    * ``stereo(frame) -> Disparity`` (:class:`services.stereo.step.StereoStep`)
    * ``uon``: an object with ``heatmap(frame) -> Heat`` and ``stixels(heat, disparity) -> StixelFrame``
      (:class:`services.uon.step.UonStep`), or None
    * ``fpht(frame, disparity) -> StixelFrame`` (:func:`services.fpht.step.fpht_step` bound to its
      config), or None
    * ``extra``: further baselines ``name -> fn(left, right, disparity, camera_proc, probs) -> columns``
      on the disparity's grid

    ``prob_variants`` (name → FusionConfig field overrides) adds Fusion-Prob results fused with
    other settings from the same channel messages (cheap: the detectors run once).
    """

    def __init__(self, stereo: Callable, uon=None, fpht: Callable | None = None, fusion: FusionConfig | None = None,
                 extra: dict[str, Callable] | None = None, prob_variants: dict[str, dict] | None = None) -> None:
        self.stereo = stereo
        self.uon = uon
        self.fpht = fpht
        self.fusion = fusion or FusionConfig()
        self.extra = dict(extra or {})
        self.variants = {name: FusionConfig.model_validate({**self.fusion.model_dump(), **over})
                         for name, over in (prob_variants or {}).items()}

    @classmethod
    def build(cls, model_path: str | None = None, *, stereo_cfg=None, uon_cfg=None, fpht_cfg=None,
              fusion_cfg: FusionConfig | None = None, threads: int | None = None,
              providers: list[str] | None = None, baselines: bool = True,
              processing_width: int | None = None, prob_variants: dict[str, dict] | None = None) -> "Pipeline":
        """The steps of the real services (imports here: onnxruntime is slow to import).

        ``processing_width`` overrides the stereo and UON configs' widths (one grid for both).
        """
        from services.fusion.channels import build_steps

        steps = build_steps(model_path, stereo_cfg=stereo_cfg, uon_cfg=uon_cfg, fpht_cfg=fpht_cfg, threads=threads,
                            providers=providers, baselines=baselines, processing_width=processing_width)
        return cls(fusion=fusion_cfg, prob_variants=prob_variants, **steps)

    def run(self, left: np.ndarray, right: np.ndarray, camera: m.CameraModel) -> PipelineResult:
        """Detect on one rectified pair; ``camera`` describes the input images."""
        header = m.Header(source=OFFLINE_SOURCE, frame_id=0, stamp_ns=time.time_ns())
        return self.run_frame(m.StereoFrame(header=header, camera=camera, left=left, right=right))

    def run_frame(self, frame: m.StereoFrame) -> PipelineResult:
        """Every step on one camera frame, in the order the bus connects them."""
        t: dict[str, float] = {}
        disp = _timed(t, "stereo", self.stereo, frame)
        parts: dict = {CAMERA_PART: frame, "disparity": disp}
        heat = None
        if self.uon is not None:
            heat = _timed(t, "uon", self.uon.heatmap, frame)
            parts["heatmap"] = heat.message
            parts["uon"] = _timed(t, "uon_stixels", self.uon.stixels, heat, disp)
        if self.fpht is not None:
            parts["fpht"] = _timed(t, "fpht", self.fpht, frame, disp)
        missing = [p for p in ("heatmap", "uon", "fpht") if p not in parts]
        fused = _timed(t, "fusion", fuse, parts, missing, self.fusion)
        methods = self._methods(parts, fused, missing)
        for name, fn in self.extra.items():
            methods[name] = _timed(t, name, self._baseline, fn, frame, disp, parts.get("heatmap"))
        t["total"] = sum(t.values())
        stixels = {k: parts[k] for k in ("uon", "fpht") if k in parts}
        stixels["fusion"] = fused.message
        return PipelineResult(disparity=disp, heatmap=parts.get("heatmap"), stixels=stixels, fused=fused,
                              methods=methods, timings_ms=t)

    def _methods(self, parts: dict, fused: Fused, missing: list[str]) -> dict[str, dict]:
        methods = table_methods(parts.get("uon"), parts.get("fpht"), fused.message, self.fusion, fused.candidates_or)
        for name, vcfg in self.variants.items():
            methods[name] = columns_of(fuse(parts, missing, vcfg).message)
        return methods

    @staticmethod
    def _baseline(fn: Callable, frame: m.StereoFrame, disp: m.Disparity, heatmap: m.HeatMap | None) -> dict:
        d = np.asarray(disp.disparity, np.float32)
        probs = None if heatmap is None else probs_at(dequantise(heatmap.probs), d.shape)
        cols = fn(frame.left, frame.right, d, disp.camera, probs)
        return scale_columns(cols, frame.camera.width / d.shape[1])


def table_methods(uon: m.StixelFrame | None, fpht: m.StixelFrame | None, fused: m.StixelFrame, cfg: FusionConfig,
                  candidates_or: dict | None = None) -> dict[str, dict]:
    """Table I's methods of one frame from its published stixel messages (a channel that did not
    publish counts as empty): the channels, AND and OR formed by the fusion's own code, and the
    fused message. ``candidates_or``: the OR list when the fusion already formed it."""
    u, f = (firm(columns_of(x)) if x is not None else make_columns(0) for x in (uon, fpht))
    return {"fpht": f, "uon": u, "fusion-and": core.fuse_and(u, f, cfg),
            "fusion-or": candidates_or if candidates_or is not None else core.fuse_or(u, f, cfg),
            "fusion-prob": columns_of(fused)}


def _timed(t: dict[str, float], name: str, fn: Callable, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    t[name] = (time.perf_counter() - t0) * 1e3
    return out
