"""Configuration of the FPHT service (planar hypothesis tests and FPHT stixels).

Pixel quantities are at the disparity's (processing) resolution; the processing width itself is
inherited from the disparity frame the stereo service publishes.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from services.stereo.config import FAR_SPLIT_M


# the grids each FphtConfig.chroma mode tests in colour
_CHROMA_GRIDS = {"off": (), "far": ("far",), "bands": ("far", "near"), "all": ("far", "near", "grid")}


class FphtConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # --- patches and the hypothesis tests -------------------------------------------------------
    patch_size_px: int = Field(8, ge=4, le=32, description="side of a square test patch, px")
    stride_v_px: int = Field(4, ge=1, le=32, description="vertical spacing of the patch grid, px")
    stride_u_px: int = Field(4, ge=1, le=32, description="horizontal spacing of the patch grid, px")
    horizon_margin_px: int = Field(2, ge=-64, le=256,
                                   description="patch tops start this far below the flat-road horizon, px")
    min_distance_m: float = Field(5.0, gt=0, le=1000, description="nearest obstacle searched (rows below its "
                                                                  "road contact are left out), m")
    max_distance_m: float = Field(110.0, gt=0, le=10000, description="farthest obstacle searched, m")
    max_obstacle_height_m: float = Field(0.6, gt=0, le=10, description="tallest obstacle the far rows allow for, m")
    sweep_radius_px: int = Field(1, ge=1, le=8,
                                 description="the obstacle offset α_o is searched over init ± this, 1 px "
                                             "steps, then refined by a parabola")
    sweep_radius_free_px: int = Field(1, ge=1, le=8, description="the same for the free-space hypothesis")
    interpolation: Literal["linear", "cubic"] = Field("cubic", description="sub-pixel resampling of the right image")
    subpixel_phases: int = Field(8, ge=1, le=64,
                                 description="right image pre-shifted by 1/phases px steps (resampling precision)")
    slant_scale: float = Field(1.0, ge=0.0, le=3.0,
                               description="free-space slant = slant_scale · B/H (1 = the flat road's)")
    interleave: bool = Field(True, description="test odd grid columns only beside even-column candidates "
                                               "(about half the work; see detector.evaluate_patches)")
    chroma: Literal["off", "far", "bands", "all"] = Field(
        "bands",
        description="also test two opponent-colour channels and add their T (services/fpht/chroma.py): 'far' in the "
                    "far band only, 'bands' in both bands of a two-band frame, 'all' in both bands and on one grid "
                    "(inputs no wider than the processing width), 'off' never; a one-grid frame is tested grey "
                    "unless 'all'. Needs the right image in colour (the camera's right_grey off); a grey one is "
                    "tested grey and counted (grey_input). 'bands' against 'far' on the four held-out sets "
                    "(services/fpht/MODEL.md §11): FPHT detection % / FP per frame data/tune2048 60.3/0.300 -> "
                    "61.9/0.300, data/valB2048 59.1/0.250 -> 59.1/0.333, data/tune2048b 63.3/0.188 -> 63.3/0.250, "
                    "data/valB2048b 62.5/0.125 -> 66.7/0.125 (one instance more in each style, near-band colour "
                    "objects), FPHT CPU 1.15x. On one grid it was not measured on held-out frames (a rendered "
                    "1024 px box at 20 m came out 5.5 % too far with it)")
    chroma_axes: list[Literal["rg", "by"]] = Field(
        ["rg", "by"], min_length=1,
        description="the opponent-colour channels chroma tests: 'rg' (R − G)/√2, 'by' (R + G − 2B)/√6. On "
                    "data/tune2048 and data/valB2048 'by' alone finds what both find at half the cost; on two "
                    "further held-out sets rendered to decide it (data/tune2048b, data/valB2048b) both give "
                    "53.3 % / 0.625 and 62.5 % / 0.875 FP per frame, 'by' alone 53.3 % / 0.562 and 58.3 % / 0.875 "
                    "(services/fpht/MODEL.md §11)")
    presmooth_sigma_px: float = Field(1.0, ge=0, le=4, description="Gaussian blur of both images before matching, px")
    compiled: bool = Field(True, description="run the hypothesis sweeps with the numba kernels (services/fpht/"
                                             "kernels.py); False: the vectorised numpy code (same values to "
                                             "float32 rounding, slower)")
    second_stage: bool = Field(True, description="run the 1/4 px second stage on candidate patches")
    refine_margin: float | None = Field(
        2.0, ge=0, le=1e6,
        description="patches whose first (1 px) stage gives T > gamma - refine_margin get the 1/4 px second "
                    "stage; None = every tested patch")
    fine_step_px: float = Field(0.25, gt=0, le=1, description="sample spacing of the second stage, px")
    fine_half_steps: int = Field(1, ge=1, le=8, description="the second stage samples α ± this many steps")
    free_inclination_max_deg: float = Field(
        2.0, ge=0, le=30,
        description="free space may be a road plane inclined by up to ± this against the camera's road "
                    "(crests, sags, pitching); tried in the second stage")
    free_inclination_samples: int = Field(3, ge=1, le=9, description="inclinations tried, evenly spaced")
    max_fit_ratio: float = Field(2.0, gt=0, le=1e6,
                                 description="obstacle points need SSD_o / (n·σ_r²) at most this (the plane fits)")
    min_sgm_valid_share: float = Field(0.5, ge=0, le=1,
                                       description="obstacle points need SGM values on this share of the patch")
    gamma: float = Field(
        12.0, ge=-1000.0, le=10000.0,
        description="decision threshold on T = (SSD_f - SSD_o)/σ_r²; obstacle where T > gamma. The working "
                    "point is chosen with the fusion, by the figure Table I reports, on held-out rendered "
                    "frames only (`python -m services.fusion.tune --gammas 9,12,16,25`, data/tune2048: 40 "
                    "train-split frames, and data/valB2048: 12 style-B frames), never the test split: with the "
                    "visibility rules of services/fpht/MODEL.md §6b, γ = 9 … 25 give the same Fusion-Prob at "
                    "≤ 0.5 FP per frame (53.4 % and 59.1 %); of those γ = 12 has FPHT's best detection out of "
                    "style (59.1 % at 0.42 FP per frame against 54.5 % at γ = 16) at fewer FPs than γ = 9 "
                    "(data/tune2048: 53.4 % at 0.65 against 0.70)")
    gamma_far: float | None = Field(
        4.0, ge=-1000.0, le=10000.0,
        description="γ a far-band patch (input resolution, road beyond split_m) needs to be a point, where "
                    "obstacles are a few pixels tall and their T stays low; None = gamma. With "
                    "min_cluster_t_sum deciding the clusters, 4 on data/tune2048 (services/fpht/MODEL.md §8)")
    noise_sigma: float | None = Field(None, gt=0, le=64,
                                      description="grey-level noise σ of one image; None = estimated per frame")
    noise_sigma_min: float = Field(1.0, gt=0, le=64, description="floor of the estimated σ, grey levels")
    model_sigma_px: float = Field(0.1, ge=0, le=5,
                                  description="disparity error a planar model leaves (resampling, surface "
                                              "relief), px; adds (model_sigma_px·∂L/∂u)² to the residual variance")
    min_texture_snr: float = Field(1.0, ge=0, le=1e6,
                                   description="patches whose left variance / σ² is below this are not tested")
    init_valid_fraction: float = Field(0.3, ge=0, le=1,
                                       description="SGM initialises a patch when this share of it is valid; "
                                                   "else the flat-road disparity does")
    # --- visibility (services/fpht/visibility.py) -------------------------------------------------
    visibility: bool = Field(True, description="leave out patches whose road the right camera cannot see "
                                               "(hidden behind a nearer surface to their right)")
    # 0.0 and 0.5 px (were 0.05 and 1.0): on data/tune2048 at γ = 16 FPHT's false positives per frame
    # 2.05 -> 1.70 at the same 44.8 % detection, Fusion-Prob unchanged (services.fusion.tune --fpht ...)
    max_hidden_share: float = Field(0.0, ge=0, le=1, description="patches with more hidden road than this "
                                                                "share are untestable")
    tall_occluders_only: bool = Field(True, description="only surfaces taller than max_obstacle_height_m hide "
                                                        "road (visibility.tall_surface_mask)")
    # on data/tune2048 at γ = 16 FPHT 51.7 % at 1.18 FP per frame -> 51.7 % at 1.00, data/valB2048
    # 54.5 % at 0.92 -> 54.5 % at 0.58 (services/fpht/MODEL.md §6b; 1.0 px: 1.02 and 0.58)
    nearer_occluders: bool = Field(True, description="an obstacle point is also untestable where, as road, it would "
                                                     "be hidden behind a surface of any height right of it that is "
                                                     "nearer than its own obstacle plane "
                                                     "(visibility.hidden_behind_nearer)")
    nearer_margin_px: float = Field(0.5, ge=0, le=64, description="'nearer': SGM d > α_o + this + nearer_margin_rel·α_o")
    nearer_margin_rel: float = Field(0.05, ge=0, le=1)
    visibility_tol_px: float = Field(0.5, ge=0, le=64, description="disparity margin of the visibility test, px")
    skip_tall_share: float | None = Field(
        0.5, ge=0, le=1,
        description="patches with more than this share of their SGM pixels on a surface taller than "
                    "max_obstacle_height_m (visibility.tall_surface_mask: cars, walls, trees) are not tested: "
                    "no obstacle of the spec, and their stixels would be dropped as tall surfaces. "
                    "None tests them")
    # --- bands (services/common/bands.py) ---------------------------------------------------------
    split_m: float = Field(FAR_SPLIT_M, gt=0, le=1000,
                           description="road distance between the far band (input resolution) and the near "
                                       "band (the disparity's); a stixel belongs to the band of its foot row. "
                                       "The stereo config's split_m must be the same")
    # --- clustering into stixels ----------------------------------------------------------------
    cluster_disparity_tol_px: float = Field(1.5, ge=0, le=64,
                                            description="neighbouring obstacle points join when their "
                                                        "disparities differ by at most this + rel · d")
    cluster_disparity_tol_rel: float = Field(0.1, ge=0, le=1)
    min_cluster_llr: float = Field(0.0, ge=0, le=1e6,
                                   description="clusters need a mean −llr (= T/2) above gamma/2 + this")
    min_cluster_points: int = Field(1, ge=1, le=1000, description="smaller clusters are discarded")
    min_stixel_t_sum: float = Field(15.0, ge=0, le=1e7, description="each stixel's own points' T must add up to this "
                                                                   "(0 = no such test). 10 on data/tune2048: FPHT 1.57 -> 1.45 FP per frame at the same "
                                                                   "53.4 %; 15 with 8 input px stixels in both bands: 1.25 -> 1.18 (data/valB2048 "
                                                                   "1.08 -> 0.92), the same detection and Fusion-Prob (20: one instance fewer)")
    min_cluster_t_sum: float = Field(30.0, ge=0, le=1e7,
                                     description="clusters need their points' T to add up to this (0 = no such test; "
                                                 "γ then decides per point). 30 with gamma_far 4 and one-point "
                                                 "clusters on data/tune2048: FPHT 48.3 -> 55.2 % detection at 2.05 "
                                                 "-> 2.08 FP per frame (MODEL.md §8)")
    fit_to_sgm: bool = Field(True, description="shrink each stixel to the SGM pixels at its disparity "
                                               "(where there are at least fit_min_share of them)")
    fit_min_share: float = Field(0.2, ge=0, le=1)
    fit_tol_px: float = Field(0.5, ge=0, le=64, description="agreement of SGM with a stixel: tol_px + tol_rel·d")
    fit_tol_rel: float = Field(0.02, ge=0, le=1)
    fit_drop_share: float | None = Field(None, ge=0, le=1,
                                         description="drop a stixel SGM contradicts where SGM is valid on this share")
    drop_tall_surfaces: bool = Field(True, description="drop stixels on surfaces SGM sees rising higher than "
                                                       "max_obstacle_height_m (cars, walls, posts; "
                                                       "detector.on_tall_surface)")
    # with nearer_occluders, on data/tune2048 at γ = 16 FPHT 1.00 -> 0.62 FP per frame, data/valB2048
    # 0.58 -> 0.42, the same detection (services/fpht/MODEL.md §6)
    tall_counts_nearer: bool = Field(True, description="the tall-surface test also counts SGM pixels nearer than the "
                                                       "stixel in the rows it reads: a stixel beneath a nearer "
                                                       "surface (a car's body above its wheel or sill) is that "
                                                       "surface's lower part or the road under it")
    # on data/tune2048 at γ = 12 FPHT 0.45 -> 0.40 FP per frame, data/valB2048 unchanged, the same
    # detection (services/fpht/MODEL.md §6)
    tall_min_valid_share: float | None = Field(0.3, ge=0, le=1,
                                               description="the tall-surface test also counts a window where SGM "
                                                           "has values on at least this share of the pixels and "
                                                           "half of those agree (SGM has none on a car's untextured "
                                                           "body); None: half of all its pixels must agree")
    far_range_limit: bool = Field(True, description="in the far band, SGM values at the road's disparity of its last "
                                                    "row or more always occlude, and obstacle points nearer than "
                                                    "that are the near band's (bands.detect_bands)")
    # 8 -> 12 with far-band stixels 4 px wide: data/tune2048 FPHT 0.43 -> 0.38 FP per frame, the same
    # detection on both held-out sets (10 and 14 the same; 16 loses a cone beside a wall on data/valB2048)
    tall_surface_reach_px: int = Field(12, ge=0, le=256,
                                       description="the tall-surface test also tries the stixel's columns shifted "
                                                   "by up to this many px (of the disparity it runs on) either way: "
                                                   "patches fatten a car onto the road beside it")
    cell_lift: float = Field(0.5, ge=-1, le=1,
                             description="a point's cell (stride_v rows) is lifted by this many strides above "
                                         "its patch centre")
    columns_from_points: bool = Field(False, description="a stixel spans only the columns its point cells "
                                                         "cover (not the whole stixel_width band)")
    # In two bands 8 input px (was 8 px of each band's grid: 16 input px in the near band). On the
    # style-B validation frames FPHT 50.0 % at 1.25 FP per frame -> 54.5 % at 1.08 and Fusion-Prob
    # 50.0 -> 54.5 % (22 instances); data/tune2048: FPHT 53.4 % at 1.15 -> 51.7 % at 1.25, Fusion-Prob
    # 53.4 % both (services.fusion.tune --fpht stixel_width_px=…, services/fpht/MODEL.md §8)
    stixel_width_px: int = Field(8, ge=1, le=128,
                                 description="column band of one stixel: input px where the far band applies "
                                             "(both bands' stixels are this wide in the input), else px of the "
                                             "disparity's grid")
    # On data/tune2048 FPHT 50.8 % at 0.40 FP per frame -> 55.6 % at 0.43 and Fusion-Prob at <= 0.5 FP
    # 50.8 -> 55.6 %; data/valB2048 59.1 % at 0.42 -> 0.33 (3 px: 57.1 % at 0.53; 6 px: 54.0 % at 0.40
    # and 54.5 % out of style; services/fpht/MODEL.md §6)
    far_stixel_width_px: int | None = Field(4, ge=1, le=128,
                                            description="column band of one far-band stixel, input px (its "
                                                        "obstacles are a few px wide: an 8 px band holds half of "
                                                        "a 6 px box); None: stixel_width_px")
    # On the four held-out sets (tune2048, valB2048, tune2048b, valB2048b) FPHT 60.3/0.275, 59.1/0.250,
    # 53.3/0.312, 62.5/0.250 (detection % / FP per frame) -> 60.3/0.300, 59.1/0.250, 63.3/0.188,
    # 62.5/0.125; Fusion-Prob 56.7 -> 66.7 % on tune2048b, valB2048b 0.250 -> 0.125 FP per frame, nothing
    # worse; FPHT 1.3-1.4x CPU (services/fpht/MODEL.md §13)
    far_stride_u_px: int | None = Field(
        2, ge=1, le=32,
        description="column spacing of the far band's patch grid, input px (None: stride_u_px). Its obstacles "
                    "are 3-10 px wide: at 4 px one can sit between two patch positions. The far band's T-sum "
                    "rules (min_cluster_t_sum, min_stixel_t_sum) are scaled by stride_u_px / far_stride_u_px: "
                    "overlapping patches count each pixel that much more often")
    near_min_stixel_t_sum: float | None = Field(
        30.0, ge=0, le=1e7,
        description="min_stixel_t_sum in the near band, where obstacles span many patches (None: "
                    "min_stixel_t_sum). With near_min_cluster_points 3, on four held-out sets the same detection "
                    "at fewer false positives per frame: data/tune2048 0.425 -> 0.350, data/valB2048 0.333 -> "
                    "0.250, data/tune2048b 0.625 -> 0.375, data/valB2048b 0.875 -> 0.375 (50 loses an instance "
                    "out of style); the ones removed were single points on marking edges and strips beside "
                    "near obstacles")
    near_min_cluster_points: int | None = Field(
        3, ge=1, le=1000, description="min_cluster_points in the near band (None: min_cluster_points); 3 alone: "
                                      "0.375, 0.333, 0.375 and 0.688 FP per frame on those sets, the same detection")
    min_disparity_px: float = Field(1.0, ge=0, le=512, description="obstacle points nearer the horizon are ignored")
    # --- the tentative tier (the fusion's, services/fusion/frame.py) -------------------------------
    tentative_min_cluster_t_sum: float | None = Field(
        15.0, ge=0, le=1e7,
        description="in the far band FPHT also publishes, marked tentative, the stixels of weaker clusters where "
                    "no firm stixel lies: points from tentative_gamma_far on the same tested patches, clusters "
                    "whose T adds up to this, stixels to tentative_min_stixel_t_sum (both scaled like the firm "
                    "sums). FPHT's own output (its figures, AND, OR) is the firm stixels; the fusion reports a "
                    "tentative one only where UON sees an obstacle too (FusionConfig.tentative_min_p_obstacle). "
                    "None: no tentative tier. On six held-out sets Fusion-Prob 119 -> 126 of 185 at 27 -> 36 false "
                    "positives; 10: 126 at 43; the same tier in the near band too: no instance more "
                    "(services/fpht/MODEL.md §15)")
    tentative_min_stixel_t_sum: float = Field(5.0, ge=0, le=1e7,
                                              description="each tentative stixel's own points' T must add up to this")
    tentative_gamma_far: float | None = Field(
        2.0, ge=-1000.0, le=10000.0,
        description="γ of a tentative far-band point (None: gamma_far); the patches tested and refined are the "
                    "firm test's, only the points differ. 1: one instance fewer at three false positives more")
    tentative_gamma_grid: float | None = Field(
        None, ge=-1000.0, le=10000.0,
        description="γ of a tentative point on the one grid of an input no wider than the processing width "
                    "(None: no tentative tier there). On two 1024 px held-out sets (data/tune1024, data/valB1024: "
                    "40 frames, 66 instances) 2, 4 and 6 find no instance more and add 4-7 and 1-2 false positives "
                    "(services/fpht/MODEL.md §15)")
    reverse_test: bool = Field(
        True,
        description="test every kept obstacle point the other way round as well (its right patch explained in the left "
                    "image, services/fpht/reverse.py) and keep it only where that statistic also exceeds the band's "
                    "γ. On four held-out sets the same detection at fewer false positives per frame: data/tune2048 "
                    "0.350 -> 0.275, data/valB2048 0.250 either way, data/tune2048b 0.375 -> 0.312, data/valB2048b "
                    "0.375 -> 0.250 (services/fpht/MODEL.md §12)")

    edge_strip: Literal["off", "near", "all"] = Field(
        "near",
        description="leave out obstacle points whose patch's evidence (the columns the obstacle plane explains "
                    "better) lies right of the point's own cell: road beside an obstacle's left edge that the right "
                    "camera cannot see (services/fpht/evidence.py). 'near': points on road nearer than split_m, in "
                    "the near band and on the one grid of a narrower input; 'all': every point, the far band's too. "
                    "On six held-out sets at 2048 px (112 frames, 185 instances; services/fpht/MODEL.md §14) 'near' "
                    "keeps all 117 detections at 27 instead of 38 false positives, 'all' has 20 but loses 9 "
                    "instances; at 1024 px (one grid, 40 frames, 66 instances) 'near' 22 of 66 at 23 instead of 38 "
                    "false positives")
    reverse_evidence: bool = Field(
        False,
        description="after the reverse test a point's evidence is min(T, T_r), what both directions agree on: the "
                    "cluster and stixel sums and the stixel's llr use it (False: T alone). On the four held-out sets "
                    "the same detection at fewer false positives per frame (data/tune2048 0.300 -> 0.275, "
                    "data/tune2048b 0.188 -> 0.125, data/valB2048 and data/valB2048b unchanged), but on the style-A "
                    "test split one instance fewer (FPHT 72.7 -> 70.9 %), so off: no detection figure may get worse "
                    "(services/fpht/MODEL.md §12)")

    def tentative_config(self, where: Literal["far", "near", "grid"]) -> "FphtConfig | None":
        """The rules of the tentative tier on grid ``where`` (its γ and T sums in place of the firm
        ones; this config being the band's), or None: the tier is the far band's and, with
        ``tentative_gamma_grid``, the one grid's."""
        if self.tentative_min_cluster_t_sum is None or where == "near":
            return None
        gamma = self.tentative_gamma_far if where == "far" else self.tentative_gamma_grid
        if where == "grid" and gamma is None:
            return None
        return self.model_copy(update={
            "gamma": self.gamma if gamma is None else gamma,
            "min_cluster_t_sum": self.tentative_min_cluster_t_sum,
            "min_stixel_t_sum": self.tentative_min_stixel_t_sum, "tentative_min_cluster_t_sum": None})

    def edge_strip_in(self, where: Literal["far", "near", "grid"]) -> bool:
        """Whether ``edge_strip`` tests (some of) the points of the far band, the near band or the one grid."""
        return self.edge_strip == "all" or (self.edge_strip == "near" and where != "far")

    def chroma_in(self, where: Literal["far", "near", "grid"]) -> bool:
        """Whether ``chroma`` tests the colour channels in the far band, the near band, or on the one
        grid of an input no wider than the processing width."""
        return where in _CHROMA_GRIDS[self.chroma]

    @model_validator(mode="after")
    def _check(self) -> "FphtConfig":
        if self.min_distance_m >= self.max_distance_m:
            raise ValueError("min_distance_m must be smaller than max_distance_m")
        if self.stride_v_px > self.patch_size_px or self.stride_u_px > self.patch_size_px:
            raise ValueError("grid strides must not exceed patch_size_px (patches would leave gaps)")
        return self
