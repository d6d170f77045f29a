"""The whole detection pipeline in one process, on one stereo pair (used by `detect` and `eval`).

It calls the same pure functions the services run (SGM, UON inference and stixels, FPHT, fusion),
so offline figures are those of the running system. All detectors work on the disparity's grid
(the processing resolution); results come back on that grid and scaled to input pixels.

Methods (names as in the evaluation): ``fpht``, ``uon``, ``fusion-and``, ``fusion-or``,
``fusion-prob`` (above ``p_thresh``); ``candidates`` holds every Fusion-Prob candidate with its
confidence (for threshold sweeps).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from proto.messages import CameraModel
from services.common.stixels import make_columns, scale_columns
from services.fusion import core
from services.fusion.config import FusionConfig
from services.uon.inference import probs_at

METHODS = ("fpht", "uon", "fusion-and", "fusion-or", "fusion-prob")
# Fusion-Prob with the clustering prior pulling FPHT's cue towards neutral instead of towards
# "free space" (FusionConfig.fpht_prior_mode); evaluated beside the paper's reading
PROB_VARIANTS = {"fusion-prob-shrink": {"fpht_prior_mode": "shrink"}}


@dataclass
class PipelineResult:
    disparity: np.ndarray  # (h, w) float32 px on the processing grid, 0 invalid
    camera_proc: CameraModel
    probs: np.ndarray | None  # (3, h, w) float32 on the processing grid
    methods_proc: dict[str, dict]  # method → columns on the processing grid
    candidates_proc: dict  # every Fusion-Prob candidate (confidence set), processing grid
    scale: float  # input width / processing width
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def methods(self) -> dict[str, dict]:
        """Method → columns in input-image pixels."""
        return {k: scale_columns(v, self.scale) for k, v in self.methods_proc.items()}

    @property
    def candidates(self) -> dict:
        return scale_columns(self.candidates_proc, self.scale)


class Pipeline:
    """The channels, built once, and :meth:`run` per pair.

    Each channel is a callable so tests and partial builds can replace one:

    * ``stereo(left, right, camera) -> (disparity, camera_proc)``
    * ``uon(left) -> probs (3, H, W)`` on any grid (resized to the disparity's here)
    * ``uon_stixels(probs, disparity, camera_proc) -> columns``
    * ``fpht(left, right, disparity, camera_proc) -> columns``
    * ``extra``: further baselines ``name -> fn(left, right, disparity, camera_proc, probs) -> columns``

    ``prob_variants`` (name → FusionConfig field overrides) adds Fusion-Prob results scored with
    other settings from the same candidates (cheap: the detectors run once).
    """

    def __init__(self, stereo: Callable, uon: Callable | None, uon_stixels: Callable | None,
                 fpht: Callable | None, fusion: FusionConfig | None = None,
                 extra: dict[str, Callable] | None = None, prob_variants: dict[str, dict] | None = None) -> None:
        self.stereo = stereo
        self.uon = uon
        self.uon_stixels = uon_stixels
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
        """The pipeline of the real services (imports here: onnxruntime is slow to import).

        ``processing_width`` overrides the stereo and UON configs' widths (one grid for both).
        """
        from services.fusion.channels import build_channels

        channels = build_channels(model_path, stereo_cfg=stereo_cfg, uon_cfg=uon_cfg, fpht_cfg=fpht_cfg,
                                  threads=threads, providers=providers, baselines=baselines,
                                  processing_width=processing_width)
        return cls(fusion=fusion_cfg, prob_variants=prob_variants, **channels)

    def run(self, left: np.ndarray, right: np.ndarray, camera: CameraModel) -> PipelineResult:
        """Detect on one rectified pair; ``camera`` describes the input images."""
        t: dict[str, float] = {}
        t0 = time.perf_counter()
        disparity, cam = self.stereo(left, right, camera)
        t["stereo"] = _ms(t0)
        grid = disparity.shape
        empty = make_columns(0)

        probs = None
        uon_cols = empty
        if self.uon is not None:
            t0 = time.perf_counter()
            probs = probs_at(np.asarray(self.uon(left), np.float32), grid)
            t["uon"] = _ms(t0)
            if self.uon_stixels is not None:
                t0 = time.perf_counter()
                uon_cols = self.uon_stixels(probs, disparity, cam)
                t["uon_stixels"] = _ms(t0)
        fpht_cols = empty
        if self.fpht is not None:
            t0 = time.perf_counter()
            fpht_cols = self.fpht(left, right, disparity, cam)
            t["fpht"] = _ms(t0)

        t0 = time.perf_counter()
        cfg = self.fusion
        f_and = core.fuse_and(uon_cols, fpht_cols, cfg)
        f_or = core.fuse_or(uon_cols, fpht_cols, cfg)
        cands = core.score_candidates(f_or, probs, disparity, cam, cfg)
        f_prob = core.above_threshold(cands, cfg.p_thresh)
        t["fusion"] = _ms(t0)

        methods = {"fpht": fpht_cols, "uon": uon_cols, "fusion-and": f_and, "fusion-or": f_or,
                   "fusion-prob": f_prob}
        for name, vcfg in self.variants.items():
            methods[name] = core.above_threshold(core.score_candidates(f_or, probs, disparity, cam, vcfg),
                                                 vcfg.p_thresh)
        for name, fn in self.extra.items():
            t0 = time.perf_counter()
            methods[name] = fn(left, right, disparity, cam, probs)
            t[name] = _ms(t0)
        t["total"] = sum(t.values())
        return PipelineResult(disparity=disparity, camera_proc=cam, probs=probs, methods_proc=methods,
                              candidates_proc=cands, scale=camera.width / disparity.shape[1], timings_ms=t)


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
