"""Configuration of the Stixel World baselines (Pfeiffer & Franke 2011; Schneider et al. 2016).

Costs are negative log probabilities in nats; a data cost is summed over the *cells* of a segment
(one cell = ``row_step`` rows × ``stixel_width`` columns, represented by its median disparity).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class StixelWorldConfig(BaseModel):
    """Settings of the column-wise ground / object / sky segmentation. Disparities in px."""

    model_config = ConfigDict(extra="forbid")

    # discretisation
    stixel_width: int = Field(8, ge=1, le=64, description="columns per stixel band, px")
    row_step: int = Field(2, ge=1, le=16, description="rows per cell of the column DP, px")
    min_valid_fraction: float = Field(
        0.3, gt=0.0, le=1.0, description="share of valid pixels a cell needs to carry a disparity")
    max_disparity_px: float = Field(128.0, gt=1.0, le=1024.0,
                                    description="largest disparity of the model (range of the outlier law), px")

    # measurement model
    disparity_sigma_px: float = Field(1.0, gt=0.0, le=16.0, description="disparity noise of objects and sky, px")
    road_sigma_rel: float = Field(
        0.02, ge=0.0, le=1.0,
        description="extra ground noise as a share of the road disparity (pitch and height errors grow with d)")
    outlier_probability: float = Field(0.3, gt=0.0, lt=1.0,
                                       description="share of valid cells drawn uniformly from [0, max_disparity]")
    p_invalid: float = Field(0.2, gt=0.0, lt=1.0, description="probability of an invalid cell on ground or objects")
    p_invalid_sky: float = Field(0.7, gt=0.0, lt=1.0,
                                 description="probability of an invalid cell on the sky (textureless, no match)")
    object_disparity_step_px: float = Field(
        0.25, gt=0.01, le=2.0, description="bin of the object cost table (linearly interpolated), px")

    # priors (costs in nats)
    segment_cost: float = Field(8.0, ge=0.0, le=100.0, description="cost of every new segment (length prior)")
    gravity_cost: float = Field(8.0, ge=0.0, le=1000.0,
                                description="object on ground whose disparity is below the road's there (floats)")
    below_ground_cost: float = Field(6.0, ge=0.0, le=1000.0,
                                     description="object on ground whose disparity is above the road's (sunk)")
    gravity_tolerance_px: float = Field(1.5, ge=0.0, le=64.0,
                                        description="disparity gap to the road tolerated at an object's foot, px")
    order_cost: float = Field(8.0, ge=0.0, le=1000.0,
                              description="segment above an object that is nearer than the object")
    sky_below_horizon_cost: float = Field(
        1.5, ge=0.0, le=100.0, description="per cell of sky where the road is expected (below its horizon)")
    order_tolerance_px: float = Field(1.0, ge=0.0, le=64.0, description="disparity overlap tolerated by ordering, px")

    # road profile (v-disparity)
    road_bin_px: float = Field(0.5, gt=0.01, le=4.0, description="disparity bin of the v-disparity histogram, px")
    road_window_rel: float = Field(
        0.3, gt=0.0, le=2.0,
        description="per-row modes are searched within ±(this share + road_window_px) of the camera's flat road")
    road_window_px: float = Field(1.5, ge=0.0, le=64.0, description="absolute part of the road search window, px")
    road_min_votes: float = Field(0.05, gt=0.0, le=1.0,
                                  description="share of a row's pixels its mode needs to count as a road sample")
    road_knots: int = Field(5, ge=1, le=32, description="pieces of the piecewise-linear road profile fit")
    road_prior_weight: float = Field(
        2.0, ge=0.0, le=1e6, description="pull of each knot towards the camera's flat road, in sample weights")
    road_huber_px: float = Field(1.0, gt=0.0, le=16.0, description="Huber scale of the robust road fit, px")
    min_road_rows: int = Field(10, ge=2, le=4096,
                               description="road samples needed to trust the fit; fewer: the flat camera road")

    # output
    min_object_cells: int = Field(1, ge=1, le=4096, description="shortest obstacle stixel reported, cells")
    foot_tolerance_px: float = Field(
        2.0, ge=0.0, le=64.0,
        description="an object stands on the road when its disparity is within this of the road at its foot, px")

    # Semantic Stixels
    semantic_weight: float = Field(1.0, ge=0.0, le=100.0,
                                   description="weight of the semantic cost −log p(class) per cell against the disparity")
    semantic_floor: float = Field(1e-3, gt=0.0, lt=0.5, description="probabilities are clipped below at this")
    semantic_obstacle_only: bool = Field(
        False, description="Semantic Stixels report only object segments labelled obstacle (else obstacle or background)")

    @model_validator(mode="after")
    def _check(self) -> "StixelWorldConfig":
        if self.p_invalid_sky <= self.p_invalid:
            # sky is the model that expects missing disparities; otherwise invalid cells never favour it
            raise ValueError(f"p_invalid_sky ({self.p_invalid_sky}) must exceed p_invalid ({self.p_invalid})")
        return self
