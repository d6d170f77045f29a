"""Configuration of the fusion (paper §III-C); every constant of the scheme is a field here."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class FusionConfig(BaseModel):
    """Defaults: the paper's constants except where PAPER_FUSION lists another value: p_fpht_missing
    and the point prior, chosen with FPHT's γ on held-out renders by ``python -m services.fusion.tune``;
    UON's cue and p_thresh, chosen by ``python -m services.fusion.working_point`` on held-out reports
    grouped by look; the tentative tier (README, Table I and the tuning table)."""

    model_config = ConfigDict(extra="forbid")

    # correspondence of a UON and an FPHT stixel: intersection over the smaller area
    overlap_min: float = Field(0.5, ge=0.0, le=1.0, description="overlap for two stixels to correspond")
    duplicates: Literal["fpht", "both"] = Field(
        "fpht", description="corresponding UON and FPHT stixels: fpht = keep the FPHT one only (the paper); "
                            "both = keep both as candidates (a tight UON stixel then survives beside a wide "
                            "FPHT one that covers less than half obstacle)")
    # eqs. 1-2
    p_prior: float = Field(0.5, gt=0.0, lt=1.0, description="p_UOpr, prior probability of an obstacle stixel")
    p_thresh: float = Field(0.05, ge=0.0, le=1.0,
                            description="fused confidence a stixel must reach to be reported: the largest Fusion-Prob "
                                        "detection with at most 0.5 false positives per frame in each group of "
                                        "held-out sets (style A in the training palette, style A in the test "
                                        "palette, style B; python -m services.fusion.working_point). Chosen with "
                                        "UON's min_confidence 0.9 and the tentative gate 0.1: 0.05, 197 of 301 "
                                        "instances at 66 false positives in 192 frames (per group 62 / 93, 67 / 104, "
                                        "68 / 104); with UON stixels from 0.8 and the gate at 0.2 the rule gave 0.15 "
                                        "and 189 at 50; with the paper's cue and prior 0.30, 186 at 60. The paper's "
                                        "0.7 is PAPER_FUSION's (lostcargo eval --p-thresh, threshold_sweep in "
                                        "metrics.json; README, tuning table)")
    uon_cue: Literal["nonfree", "obstacle"] = Field(
        "obstacle", description="eq. 3: nonfree = p(obstacle) + p(background) (the paper, PAPER_FUSION); obstacle = "
                                "p(obstacle) alone, so what UON calls background (kerbs, walls, car bodies) counts "
                                "against an obstacle. Chosen with p_thresh by the grouped rule: the same 186 "
                                "held-out instances at 52 false positives instead of 60, and fewer at every lower "
                                "false-positive count of the sweep")
    # weights of the cues' log-odds in eqs. 1-2; 1, 1, 1 is the paper's product of independent cues. Searched
    # over 168 triples on the held-out reports' candidates (working_point --weights; README, tuning table): the
    # grouped rule picks UON 0.1, FPHT 1.5, disparity 0.5 at p_thresh 0.55 (196 of 301 at 58 false positives;
    # chosen on two looks and scored on the third, each in turn, 195 at 63 against 192 at 68), but only by
    # giving up UON's veto: an FPHT stixel on road that UON calls free with a road-like disparity is then
    # reported. With the veto demanded (such a stixel, eq. 4 0.98, UON 0.01, p(D) 0.4, must stay below the
    # threshold) the best triple finds 192 at 66 false positives against the paper's 189 at 50: the paper's stay.
    weight_uon: float = Field(1.0, ge=0.0, le=10.0, description="weight of UON's cue (eq. 3) in eqs. 1-2")
    weight_fpht: float = Field(1.0, ge=0.0, le=10.0, description="weight of FPHT's cue (eq. 4) in eqs. 1-2")
    weight_disp: float = Field(1.0, ge=0.0, le=10.0, description="weight of the disparity cue (eq. 7) in eqs. 1-2")
    # eq. 4 and the clustering prior multiplied onto it
    p_fpht_missing: float = Field(0.3, gt=0.0, lt=1.0,
                                  description="p(S_FPHT) where no FPHT stixel exists: FPHT tested the patch and "
                                              "found no obstacle (0.3 tuned with services.fusion.tune; the paper "
                                              "leaves it open, PAPER_FUSION reads it as neutral 0.5)")
    fpht_prior_mode: Literal["multiply", "shrink"] = Field(
        "shrink", description="multiply: p = eq.4 · prior (the paper, PAPER_FUSION); shrink: p = 0.5 + (eq.4 - 0.5) "
                              "· prior, a weak or short cluster then counts as no evidence instead of evidence of "
                              "free space (with multiply an 11 cm stixel of llr -94 had p 0.47 and UON's free space "
                              "vetoed it). Chosen with p_thresh by the grouped rule: 189 held-out instances "
                              "against 186 at the same 52 false positives")
    # the paper's 10 points were for its grid; our FPHT stixels from true obstacles have a median of
    # 4 points at 2048 px, so the point prior only discounts single points (tuned, services.fusion.tune)
    prior_points_turn: float = Field(0.0, ge=0.0, description="point count where the FPHT prior is 0.5")
    prior_points_scale: float = Field(3.0, gt=0.0, description="sigmoid scale of the point-count prior, points")
    prior_height_turn_m: float = Field(0.10, ge=0.0, description="stixel height where the FPHT prior is 0.5, m")
    prior_height_scale_m: float = Field(0.03, gt=0.0, description="sigmoid scale of the height prior, m")
    tentative_min_p_obstacle: float | None = Field(
        0.1, ge=0.0, le=1.0,
        description="a tentative FPHT stixel (weaker evidence than FPHT's own rules, FphtConfig."
                    "tentative_min_cluster_t_sum) becomes a candidate where UON's mean p(obstacle) over its box "
                    "reaches this and no other candidate corresponds; then scored like the others. None: never. "
                    "0.1 by the grouped rule on eight held-out sets with p_thresh (0.3: 190 of 301, 0.2: 194, "
                    "0.1: 197 at 66 false positives, 0.05: 193, 0: 196; services/fpht/MODEL.md §15)")
    # eqs. 5-7
    sigma_d_px: float = Field(1.0, gt=0.0, description="disparity noise scale of the energies, px")
    min_valid_disparity_rows: int = Field(2, ge=1, description="rows with a valid disparity needed for p(D); else 0.5")
    # numerical guard for the product in eq. 1 (no cue is allowed to be certain)
    p_clip: float = Field(1e-4, gt=0.0, lt=0.5, description="cues are clipped to [p_clip, 1 - p_clip]")
    # driving corridor: the free space UON sees under a stixel's foot
    corridor_free_min: float = Field(0.0, ge=0.0, le=1.0,
                                     description="stixels whose foot rows have a mean p(free space) below this are "
                                                 "off the driving corridor: reported apart from the obstacles "
                                                 "(0 = no corridor)")
    corridor_rows: int = Field(3, ge=1, le=64, description="rows under the foot that decide the corridor, on the "
                                                           "disparity's grid")
    # node: join of the four inputs by frame_id
    deadline_ms: float = Field(600.0, gt=0.0, le=10_000.0, description="wait for missing inputs, ms after the first (FPHT runs after SGM: at 250 ms 97 % of frames were degraded on 2 cores)")
    max_pending_frames: int = Field(32, ge=1, le=1024, description="frames held open at once; older ones are closed")


# The paper's fusion (§III-C read as in services/fusion/core.py, with its constants): every field the
# tuned defaults above may depart from. `lostcargo eval` reports it beside the defaults, fused from the
# same channel messages ("Fusion-Prob, paper's fusion").
PAPER_FUSION: dict = {
    "duplicates": "fpht", "uon_cue": "nonfree", "p_prior": 0.5, "p_thresh": 0.7, "p_fpht_missing": 0.5,
    "fpht_prior_mode": "multiply", "prior_points_turn": 10.0, "prior_points_scale": 3.0,
    "prior_height_turn_m": 0.10, "prior_height_scale_m": 0.03, "sigma_d_px": 1.0, "p_clip": 1e-4,
    "corridor_free_min": 0.0, "tentative_min_p_obstacle": None, "weight_uon": 1.0, "weight_fpht": 1.0,
    "weight_disp": 1.0,
}


def corridor_enabled(cfg: FusionConfig) -> bool:
    """Whether ``cfg`` keeps stixels off the driving corridor apart (published on fusion.off_corridor)."""
    return cfg.corridor_free_min > 0
