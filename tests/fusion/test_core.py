"""Fusion equations against values worked out by hand, and the AND/OR structure."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proto.messages import CHANNEL_FPHT, CHANNEL_UON, CameraModel
from services.common.stixels import count, make_columns
from services.fusion import core
from services.fusion.config import PAPER_FUSION, FusionConfig

PAPER = FusionConfig(**PAPER_FUSION)  # the paper's constants, which these hand-worked values use

# level camera, B/H = 0.2: the road's disparity grows by 0.2 px per row
CAM = CameraModel(fx=100.0, fy=100.0, u0=50.0, v0=20.0, baseline_m=0.2, height_m=1.0, pitch_rad=0.0,
                  width=100, height=40)
H, W = 40, 100


def cols(*rows, **extra):
    """Columns from (u, width, v_top, v_bottom) tuples."""
    n = len(rows)
    base = dict(zip(("u", "width", "v_top", "v_bottom"), zip(*rows))) if n else {}
    return make_columns(n, **{k: list(v) for k, v in base.items()}, **extra)


class TestCorrespondence:
    def test_and_or_on_a_known_layout(self):
        uon = cols((10, 4, 20, 29), (40, 4, 20, 29), channels=[CHANNEL_UON] * 2)
        # first FPHT stixel overlaps UON #0 by 3/4 of its columns (>= 50 %), second overlaps nothing
        fpht = cols((11, 4, 20, 29), (70, 4, 10, 15), llr=[-3.0, -1.0], n_points=[20, 5])
        a = core.fuse_and(uon, fpht)
        o = core.fuse_or(uon, fpht)
        assert a["u"].tolist() == [11]  # the FPHT stixel is kept on the duplicate
        assert a["channels"].tolist() == [CHANNEL_UON | CHANNEL_FPHT]
        assert o["u"].tolist() == [11, 70, 40]
        assert o["channels"].tolist() == [CHANNEL_UON | CHANNEL_FPHT, CHANNEL_FPHT, CHANNEL_UON]
        assert o["llr"].tolist() == [-3.0, -1.0, 0.0]  # FPHT fields survive

    def test_duplicates_both_keeps_the_uon_stixel_beside_its_fpht_partner(self):
        uon = cols((10, 4, 20, 29), (40, 4, 20, 29), channels=[CHANNEL_UON] * 2)
        fpht = cols((11, 4, 20, 29), (70, 4, 10, 15), llr=[-3.0, -1.0], n_points=[20, 5])
        o = core.fuse_or(uon, fpht, FusionConfig(duplicates="both"))
        assert o["u"].tolist() == [11, 70, 10, 40]
        assert o["channels"].tolist() == [CHANNEL_UON | CHANNEL_FPHT, CHANNEL_FPHT, CHANNEL_UON, CHANNEL_UON]
        # AND does not change: it is the FPHT stixels with a partner
        assert core.fuse_and(uon, fpht, FusionConfig(duplicates="both"))["u"].tolist() == [11]

    def test_overlap_exactly_at_the_threshold_corresponds(self):
        uon = cols((10, 4, 20, 29))
        fpht = cols((12, 4, 20, 29))  # 2 of 4 columns: 50 %
        assert count(core.fuse_and(uon, fpht)) == 1
        assert count(core.fuse_and(uon, fpht, FusionConfig(overlap_min=0.51))) == 0

    def test_empty_inputs(self):
        e = make_columns(0)
        assert count(core.fuse_or(e, e)) == 0 and count(core.fuse_and(e, e)) == 0
        u = cols((10, 4, 20, 29))
        assert count(core.fuse_or(u, e)) == 1 and count(core.fuse_and(u, e)) == 0


stixel = st.tuples(st.integers(0, 90), st.integers(1, 10), st.integers(0, 30), st.integers(0, 9)).map(
    lambda t: (t[0], t[1], t[2], t[2] + t[3]))


@settings(max_examples=60, deadline=None)
@given(st.lists(stixel, max_size=8), st.lists(stixel, max_size=8), st.floats(0.05, 1.0))
def test_and_is_a_subset_of_or(us, fs, overlap):
    cfg = FusionConfig(overlap_min=overlap)
    uon, fpht = cols(*us), cols(*fs)
    a, o = core.fuse_and(uon, fpht, cfg), core.fuse_or(uon, fpht, cfg)
    key = lambda c: {(int(c["u"][i]), int(c["width"][i]), int(c["v_top"][i]), int(c["v_bottom"][i]))
                     for i in range(count(c))}
    assert key(a) <= key(o)
    # OR = every FPHT stixel plus each UON stixel without an FPHT partner
    u_hit, _ = core.correspondence(uon, fpht, overlap)
    assert count(o) == count(fpht) + int((~u_hit).sum())
    assert count(a) <= min(count(fpht), count(o))


class TestCues:
    def test_p_uon_is_the_mean_non_free_probability(self):
        probs = np.zeros((3, H, W), np.float32)
        probs[0] = 1.0
        # stixel rows 20-29: top 5 rows p_free 0.0 (obstacle 0.6, background 0.4), bottom 5 rows p_free 1
        probs[:, 20:25, 10:14] = np.reshape([0.0, 0.6, 0.4], (3, 1, 1))
        p = core.p_uon(cols((10, 4, 20, 29), (50, 2, 0, 0)), probs)
        assert p.tolist() == pytest.approx([0.5, 0.0])

    def test_p_uon_uses_obstacle_plus_background_not_one_minus_free(self):
        probs = np.zeros((3, H, W), np.float32)
        probs[1] = 0.25
        probs[2] = 0.25  # channels deliberately not summing to 1
        assert core.p_uon(cols((0, 4, 0, 3)), probs)[0] == pytest.approx(0.5)

    def test_p_uon_obstacle_cue_counts_background_against_the_stixel(self):
        probs = np.zeros((3, H, W), np.float32)
        probs[0] = 1.0
        probs[:, 20:25, 10:14] = np.reshape([0.0, 0.6, 0.4], (3, 1, 1))  # as above: 5 of 10 rows
        p = core.p_uon(cols((10, 4, 20, 29)), probs, cue="obstacle")
        assert p.tolist() == pytest.approx([0.3])

    def test_foot_free_share_reads_the_rows_under_the_stixel(self):
        probs = np.zeros((3, H, W), np.float32)
        probs[2] = 1.0  # background everywhere ...
        probs[:, 30:33, 10:14] = np.reshape([1.0, 0.0, 0.0], (3, 1, 1))  # ... but road under stixel 0
        c = cols((10, 4, 20, 29), (50, 4, 20, 29), (60, 4, 30, H - 1))
        share = core.foot_free_share(c, probs, rows_below=3)
        assert share.tolist() == pytest.approx([1.0, 0.0, 1.0])  # the last one stands on the image edge

    def test_p_fpht_eq4_times_prior(self):
        c = cols((0, 4, 0, 9), (0, 4, 0, 9), (0, 4, 0, 9), llr=[-2.0, -2.0, 1.0], n_points=[10, 1000, 1000],
                 height_m=[0.10, 5.0, 5.0], channels=[CHANNEL_FPHT] * 3)
        p = core.p_fpht(c, PAPER)
        eq4 = 1 / (1 + math.exp(-2.0))
        assert p[0] == pytest.approx(eq4 * 0.5 * 0.5)  # both priors at their turning points
        assert p[1] == pytest.approx(eq4, rel=1e-6)  # priors saturated
        assert p[2] == pytest.approx(1 / (1 + math.e), rel=1e-6)  # positive llr: free space is likelier

    def test_p_fpht_shrink_mode_pulls_towards_neutral(self):
        c = cols((0, 4, 0, 9), (0, 4, 0, 9), llr=[-2.0, 2.0], n_points=[10, 10], height_m=[0.10, 0.10],
                 channels=[CHANNEL_FPHT] * 2)
        p = core.p_fpht(c, PAPER.model_copy(update={"fpht_prior_mode": "shrink"}))
        eq4 = 1 / (1 + math.exp(-2.0))
        assert p.tolist() == pytest.approx([0.5 + (eq4 - 0.5) * 0.25, 0.5 - (eq4 - 0.5) * 0.25])

    def test_p_fpht_neutral_without_an_fpht_part(self):
        c = cols((0, 4, 0, 9), llr=[-9.0], channels=[CHANNEL_UON])
        assert core.p_fpht(c, PAPER)[0] == 0.5
        assert core.p_fpht(c, FusionConfig(p_fpht_missing=0.2))[0] == pytest.approx(0.2)

    def test_disparity_energies_for_an_obstacle_and_for_the_road(self):
        disp = np.zeros((H, W), np.float32)
        disp[20:30, 10:14] = 8.0  # constant: a fronto-parallel obstacle
        rows = np.arange(20, 30, dtype=np.float32)
        disp[20:30, 40:44] = (5.0 + 0.2 * (rows - 20))[:, None]  # slanted like the road
        c = cols((10, 4, 20, 29), (40, 4, 20, 29))
        e_o, e_f, n = core.disparity_energies(c, disp, 0.2)
        # mean |r - 24.5| over rows 20..29 is 2.5, times the slant 0.2
        assert e_o.tolist() == pytest.approx([0.0, 0.5])
        assert e_f.tolist() == pytest.approx([0.5, 0.0], abs=1e-6)
        p = core.p_disp(c, disp, CAM)
        assert p.tolist() == pytest.approx([1 / (1 + math.exp(-0.5)), 1 / (1 + math.exp(0.5))], abs=1e-6)

    def test_p_disp_ignores_invalid_pixels_and_is_neutral_without_disparity(self):
        disp = np.zeros((H, W), np.float32)
        disp[20:30, 10:12] = 8.0  # half the width valid; the rest 0 = invalid
        disp[20:30, 12:14] = 0.0
        disp[20, 60] = 3.0  # a single valid row in the second stixel
        c = cols((10, 4, 20, 29), (60, 4, 20, 29), (80, 4, 20, 29))
        p = core.p_disp(c, disp, CAM)
        assert p[0] == pytest.approx(1 / (1 + math.exp(-0.5)))
        assert p[1] == 0.5 and p[2] == 0.5

    def test_sigma_scales_the_energy_difference(self):
        disp = np.zeros((H, W), np.float32)
        disp[20:30, 10:14] = 8.0
        p = core.p_disp(cols((10, 4, 20, 29)), disp, CAM, FusionConfig(sigma_d_px=0.5))
        assert p[0] == pytest.approx(1 / (1 + math.exp(-1.0)))

    def test_bayesian_combination_eqs_1_2(self):
        pu, pf, pd = 0.8, 0.3, 0.6
        for prior in (0.5, 0.1):
            n = prior / (prior * pu * pf * pd + (1 - prior) * (1 - pu) * (1 - pf) * (1 - pd))
            assert core.combine([np.array([pu]), np.array([pf]), np.array([pd])], prior)[0] == pytest.approx(
                n * pu * pf * pd)

    def test_combination_of_neutral_cues_returns_the_prior(self):
        assert core.combine([np.full(3, 0.5)] * 3, 0.5).tolist() == pytest.approx([0.5] * 3)


class TestFuseProb:
    def setup_method(self):
        self.probs = np.zeros((3, H, W), np.float32)
        self.probs[0] = 1.0
        self.probs[:, 20:30, 10:14] = np.reshape([0.1, 0.8, 0.1], (3, 1, 1))
        self.disp = np.zeros((H, W), np.float32)
        self.disp[20:30, 10:14] = 8.0
        rows = np.arange(20, 30, dtype=np.float32)
        self.disp[20:30, 60:64] = (5.0 + 0.2 * (rows - 20))[:, None]

    def test_hand_computed_stixels(self):
        uon = cols((10, 4, 20, 29))  # on the obstacle, UON fired
        fpht = cols((11, 4, 20, 29), (60, 4, 20, 29), llr=[-3.0, -4.0], n_points=[40, 12], height_m=[0.4, 0.12])
        out = core.fuse_prob(uon, fpht, self.probs, self.disp, CAM, PAPER)
        assert out["u"].tolist() == [11, 60]
        # stixel 0 (columns 11-14: three of four on the confident heat map, the fourth free)
        pu0 = (3 * 0.9 + 1 * 0.0) / 4
        pf0 = 1 / (1 + math.exp(-3.0)) * core._sigmoid((40 - 10) / 3.0) * core._sigmoid((0.4 - 0.1) / 0.03)
        # disparity rows: mean over columns 11-13 (valid) = 8, column 14 invalid
        pd0 = 1 / (1 + math.exp(-0.5))
        # stixel 1 on the road: heat map says free, slanted disparity
        pu1 = 0.0
        pf1 = 1 / (1 + math.exp(-4.0)) * core._sigmoid(2 / 3.0) * core._sigmoid(0.02 / 0.03)
        pd1 = 1 / (1 + math.exp(0.5))
        exp_p = []
        for pu, pf, pd in ((pu0, pf0, pd0), (pu1, pf1, pd1)):
            pu, pf, pd = (min(max(x, 1e-4), 1 - 1e-4) for x in (pu, pf, pd))
            n = 0.5 / (0.5 * pu * pf * pd + 0.5 * (1 - pu) * (1 - pf) * (1 - pd))
            exp_p.append(n * pu * pf * pd)
        assert out["p_uon"].tolist() == pytest.approx([pu0, pu1], abs=1e-6)
        assert out["p_fpht"].tolist() == pytest.approx([pf0, pf1], abs=1e-6)
        assert out["p_disp"].tolist() == pytest.approx([pd0, pd1], abs=1e-6)
        assert out["confidence"].tolist() == pytest.approx(exp_p, abs=1e-5)
        kept = core.above_threshold(out, 0.7)
        assert kept["u"].tolist() == [11]

    def test_uon_only_stixel_gets_heat_map_and_disparity_cues(self):
        out = core.fuse_prob(cols((10, 4, 20, 29)), make_columns(0), self.probs, self.disp, CAM, PAPER)
        assert out["p_fpht"][0] == 0.5
        assert out["p_uon"][0] == pytest.approx(0.9)
        assert out["channels"][0] == CHANNEL_UON

    def test_missing_heat_map_and_disparity_are_neutral(self):
        out = core.fuse_prob(cols((10, 4, 20, 29)), make_columns(0), None, None, CAM, PAPER)
        assert out["p_uon"][0] == 0.5 and out["p_disp"][0] == 0.5
        assert out["confidence"][0] == pytest.approx(0.5)

    def test_threshold_is_not_applied_inside(self):
        fpht = cols((60, 4, 20, 29), llr=[5.0], n_points=[1], height_m=[0.01])
        out = core.fuse_prob(make_columns(0), fpht, self.probs, self.disp, CAM)
        assert count(out) == 1 and out["confidence"][0] < 0.01

    def test_grid_mismatch_is_refused(self):
        with pytest.raises(ValueError, match="disparity grid"):
            core.fuse_prob(cols((10, 4, 20, 29)), make_columns(0), self.probs[:, :20], self.disp, CAM)

    def test_malformed_stixel_is_refused(self):
        with pytest.raises(ValueError, match="v_bottom < v_top"):
            core.fuse_prob(cols((10, 4, 29, 20)), make_columns(0), self.probs, self.disp, CAM)
