"""Configuration of the stereo (SGM) service: every OpenCV StereoSGBM parameter, with ranges."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from services.common.bands import TALL_TEST_TOP_M

FAR_SPLIT_M = 18.0  # stereo and FPHT split their bands here (services.common.bands.SPLIT_M is UON's)

SgbmMode = Literal["sgbm_3way", "sgbm", "hh", "hh4"]


class StereoConfig(BaseModel):
    """SGM disparity settings. Disparities are in pixels at ``processing_width``."""

    model_config = ConfigDict(extra="forbid")

    processing_width: int = Field(1024, ge=64, le=4096, description="width the pair is resized to, px")
    min_disparity: int = Field(0, ge=0, le=256, description="smallest disparity searched, px")
    num_disparities: int = Field(
        64, ge=16, le=512,
        description="number of disparities searched, px (multiple of 16); 64 covers the road down to "
                    "the bottom row and obstacles from 5 m at 1024 px for the Lost and Found rig")
    block_size: int = Field(5, ge=1, le=15, description="matching block side, px (odd)")
    # Larger than OpenCV's usual 8·block² / 32·block²: on the strongly slanted road the 3-way
    # mode's one-sided vertical path otherwise drags disparities towards the rows above
    # (measured on renders: road median error 0.93 → 0.47 px, bias −0.44 → −0.09 px, while
    # obstacle pixels stay at 0.3 px median error).
    p1: int = Field(600, ge=0, description="SGM penalty for a disparity change of 1 px (24·block²)")
    p2: int = Field(1200, ge=1, description="SGM penalty for larger disparity changes (48·block²); > p1")
    pre_filter_cap: int = Field(63, ge=1, le=63, description="clip of the x-derivative prefilter")
    uniqueness_ratio: int = Field(10, ge=0, le=100, description="best cost must beat the second by this %")
    disp12_max_diff: int = Field(1, ge=-1, le=64,
                                 description="OpenCV's internal left-right check tolerance, px; -1 = off")
    speckle_window_size: int = Field(100, ge=0, le=10000,
                                     description="largest speckle (px area) removed; 0 = no speckle filter")
    speckle_range: int = Field(2, ge=0, le=64, description="disparity variation inside one speckle, px")
    mode: SgbmMode = Field("sgbm_3way", description="sgbm_3way | sgbm (5 paths) | hh (8 paths) | hh4")
    lr_check: bool = Field(False, description="explicit left-right check with a second SGM run (2× time)")
    lr_max_diff_px: float = Field(1.0, gt=0, le=16, description="tolerance of the explicit left-right check, px")
    wire_float16: bool = Field(False, description="publish the disparity as float16 (half the bytes, ~0.03 px "
                                                   "precision at 64 px) instead of float32")
    rows_from_horizon_margin_px: int | None = Field(
        32, ge=0, le=4096,
        description="match only rows below (flat-road horizon − margin); rows above stay invalid (0). "
                    "Road obstacles lower than the camera lie below the horizon. None = whole image")

    bands: bool = Field(
        True,
        description="when the input is wider than processing_width: the far band (road beyond split_m, "
                    "services.common.bands) is matched at the input's resolution as well and published as "
                    "Disparity.far_disparity; the near band at processing_width")
    split_m: float = Field(
        FAR_SPLIT_M, gt=0, le=1000,
        description="road distance where the far band ends, m (services.common.bands). 18 m keeps a 5 cm "
                    "object at 20 m (6 px tall at 2048 px) at the input's resolution")
    near_top_m: float = Field(
        TALL_TEST_TOP_M, gt=0, le=10,
        description="the near band is matched from the row where a surface this tall standing at split_m ends "
                    "(services.common.bands): 0.96 m, the highest point FPHT's tall-surface test reads above a "
                    "stixel's foot, so that a car above a near stixel is seen at its own disparity there and not "
                    "at the end of the far band's range")
    far_disparity_margin_px: int = Field(
        0, ge=0, le=256,
        description="the far band searches disparities up to the road's at its last row plus this, input px "
                    "(rounded up to a multiple of 16): 32 for the Lost and Found rig at 2048 px; the obstacles the far band "
                    "owns stand above its split row, nearer than that road")

    # --- pacing (the node only; services/stereo/node.py) ----------------------------------------
    max_in_flight: int | None = Field(
        2, ge=1, le=64,
        description="disparities published whose frame the fusion has not yet finished (fused or dropped); "
                    "with this many in flight the node holds the newest camera frame instead of matching it, "
                    "so the cores go to frames the fusion completes. None = match every frame it can")
    in_flight_timeout_s: float = Field(
        2.0, gt=0, le=60,
        description="a frame the fusion has not answered within this no longer counts as in flight; with no "
                    "answer from the fusion for this long the node matches every frame (no fusion running)")

    @model_validator(mode="after")
    def _check(self) -> "StereoConfig":
        if self.num_disparities % 16:
            raise ValueError(f"num_disparities must be a multiple of 16, got {self.num_disparities}")
        if self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd, got {self.block_size}")
        if self.p2 <= self.p1:
            raise ValueError(f"p2 ({self.p2}) must be larger than p1 ({self.p1})")
        if self.min_disparity + self.num_disparities >= self.processing_width:
            raise ValueError("min_disparity + num_disparities must be smaller than processing_width")
        return self
