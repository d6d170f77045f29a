"""The join by frame_id and the fusion of a joined frame, including the degraded path."""

import numpy as np
import pytest

from proto import messages as m
from services.fusion.config import FusionConfig
from services.fusion.frame import NothingToFuse, fuse
from services.common.join import FrameJoin

IN_W, IN_H = 200, 80  # input image
CAM_IN = m.CameraModel(fx=200.0, fy=200.0, u0=100.0, v0=40.0, baseline_m=0.2, height_m=1.0, pitch_rad=0.0,
                       width=IN_W, height=IN_H)
CAM = CAM_IN.scaled(100)  # processing grid 100×40, road slant still 0.2 px/row


def header(fid=5):
    return m.Header(source="t", frame_id=fid, stamp_ns=123)


def messages(fid=5):
    """A frame with one obstacle at grid rows 20-29, columns 10-13 (input: rows 40-59, columns 20-27)
    seen by both detectors, and one FPHT false alarm on the road at grid columns 60-63."""
    disp = np.zeros((40, 100), np.float32)
    disp[20:30, 10:14] = 8.0
    rows = np.arange(20, 30, dtype=np.float32)
    disp[20:30, 60:64] = (5.0 + 0.2 * (rows - 20))[:, None]
    probs = np.zeros((3, 40, 100), np.float32)
    probs[0] = 1.0
    probs[:, 20:30, 10:14] = np.reshape([0.05, 0.9, 0.05], (3, 1, 1))
    hdr = header(fid)
    uon = m.StixelFrame.from_columns(hdr, "uon", 8, dict(u=[20], width=[8], v_top=[40], v_bottom=[59],
                                                         channels=[m.CHANNEL_UON]))
    fpht = m.StixelFrame.from_columns(hdr, "fpht", 8, dict(
        u=[20, 120], width=[8, 8], v_top=[40, 40], v_bottom=[59, 59], llr=[-4.0, -4.0], n_points=[30, 30],
        height_m=[0.3, 0.3], channels=[m.CHANNEL_FPHT] * 2))
    return {
        "disparity": m.Disparity(header=hdr, camera=CAM, disparity=disp, input_width=IN_W),
        "heatmap": m.HeatMap(header=hdr, probs=(probs * 255).round().astype(np.uint8), input_width=IN_W),
        "uon": uon,
        "fpht": fpht,
    }


class TestFuseParts:
    def test_complete_frame_keeps_the_obstacle_and_rejects_the_road_alarm(self):
        out = fuse(messages(), [], FusionConfig()).message
        assert (out.producer, out.method, out.degraded, out.missing) == ("fusion", "prob", False, [])
        assert out.header.frame_id == 5
        assert out.u.tolist() == [20] and out.width.tolist() == [8]  # input pixels, FPHT geometry
        assert (out.v_top.tolist(), out.v_bottom.tolist()) == ([40], [59])
        assert out.channels.tolist() == [m.CHANNEL_UON | m.CHANNEL_FPHT]
        assert out.p_uon[0] == pytest.approx(0.90, abs=0.01)  # the default cue: p(obstacle) alone
        assert out.p_disp[0] == pytest.approx(1 / (1 + np.exp(-0.5)), abs=1e-3)
        assert out.confidence[0] >= 0.7
        paper_cue = fuse(messages(), [], FusionConfig(uon_cue="nonfree")).message  # eq. 3: + p(background)
        assert paper_cue.p_uon[0] == pytest.approx(0.95, abs=0.01)

    def test_a_tentative_fpht_stixel_is_reported_only_where_uon_sees_an_obstacle(self):
        """Two tentative FPHT stixels (weaker evidence than FPHT's own rules) with no UON stixel on
        either: the one where UON's p(obstacle) is high becomes a candidate and is reported, the
        one on UON's free road is not; neither is in the OR list (FPHT's own output and UON's)."""
        parts = messages()
        del parts["uon"]
        probs = np.zeros((3, 40, 100), np.float32)
        probs[0] = 1.0
        probs[:, 20:30, 10:14] = np.reshape([0.4, 0.5, 0.1], (3, 1, 1))  # below UON's own stixel rule
        parts["heatmap"] = m.HeatMap(header=header(), probs=(probs * 255).round().astype(np.uint8), input_width=IN_W)
        f = parts["fpht"]
        parts["fpht"] = m.StixelFrame.from_columns(f.header, "fpht", 8, {
            **{k: getattr(f, k) for k in ("u", "width", "v_top", "v_bottom", "llr", "n_points", "height_m",
                                          "channels")}, "tentative": [1, 1]})
        fused = fuse(parts, ["uon"], FusionConfig(tentative_min_p_obstacle=0.3))
        assert len(fused.candidates_or["u"]) == 0
        assert fused.message.u.tolist() == [20]
        assert fused.message.channels.tolist() == [m.CHANNEL_UON | m.CHANNEL_FPHT]
        assert fuse(parts, ["uon"], FusionConfig(tentative_min_p_obstacle=0.6)).message.u.tolist() == []
        assert fuse(parts, ["uon"], FusionConfig(tentative_min_p_obstacle=None)).message.u.tolist() == []

    def test_a_tentative_stixel_beside_a_corresponding_candidate_is_not_a_second_one(self):
        parts = messages()
        f = parts["fpht"]
        cols = {k: np.concatenate([getattr(f, k), getattr(f, k)[:1]]) for k in
                ("u", "width", "v_top", "v_bottom", "llr", "n_points", "height_m", "channels")}
        cols["u"][2] += 2  # a tentative copy of the obstacle's stixel, mostly over it
        parts["fpht"] = m.StixelFrame.from_columns(f.header, "fpht", 8, {**cols, "tentative": [0, 0, 1]})
        assert fuse(parts, [], FusionConfig()).message.u.tolist() == [20]

    def test_corridor_reports_a_stixel_off_the_free_space_apart(self):
        parts = messages()
        probs = np.zeros((3, 40, 100), np.float32)
        probs[0] = 1.0
        probs[:, 20:30, 10:14] = np.reshape([0.05, 0.9, 0.05], (3, 1, 1))
        probs[:, 30:, 10:14] = np.reshape([0.0, 0.0, 1.0], (3, 1, 1))  # the obstacle stands on the verge
        parts["heatmap"] = m.HeatMap(header=header(), probs=(probs * 255).round().astype(np.uint8), input_width=IN_W)
        fused = fuse(parts, [], FusionConfig(corridor_free_min=0.5, p_thresh=0.0))
        assert fused.off_corridor["u"].tolist() == [20]  # reported apart, not dropped
        assert fused.message.u.tolist() == [120]  # the road alarm stands on free space
        assert fused.in_corridor.tolist() == [False, True]
        assert fuse(parts, [], FusionConfig(p_thresh=0.0)).message.u.tolist() == [20, 120]  # no corridor

    def test_missing_fpht_is_fused_from_the_rest_and_marked(self):
        parts = messages()
        del parts["fpht"]
        out = fuse(parts, ["fpht"], FusionConfig()).message
        assert out.degraded and out.missing == ["fpht.stixels"]
        assert out.u.tolist() == [20] and out.channels.tolist() == [m.CHANNEL_UON]
        assert out.p_fpht.tolist() == [0.5]

    def test_missing_disparity_scores_on_the_heat_map_grid(self):
        parts = messages()
        del parts["disparity"]
        cfg = FusionConfig(p_thresh=0.0)
        out = fuse(parts, ["disparity"], cfg).message
        assert out.missing == ["stereo.disparity"]
        assert out.p_disp.tolist() == [0.5, 0.5]
        assert out.p_uon[0] == pytest.approx(0.90, abs=0.01) and out.p_uon[1] == pytest.approx(0.0)

    def test_missing_heat_map_makes_the_uon_cue_neutral(self):
        parts = messages()
        del parts["heatmap"]
        out = fuse(parts, ["heatmap"], FusionConfig(p_thresh=0.0)).message
        assert out.missing == ["uon.heatmap"] and out.p_uon.tolist() == [0.5, 0.5]

    def test_no_detector_output_is_a_drop_with_a_reason(self):
        parts = messages()
        for k in ("heatmap", "uon", "fpht"):
            del parts[k]
        with pytest.raises(NothingToFuse, match="no detector output"):
            fuse(parts, ["heatmap", "uon", "fpht"], FusionConfig()).message


class TestJoin:
    def test_each_opened_frame_closes_exactly_once(self):
        j = FrameJoin(("disparity", "heatmap", "uon", "fpht"), deadline_s=0.2, max_pending=3, optional=("camera",))
        closed = []
        for fid in range(6):
            closed += j.add("camera", fid, "c", now=fid * 0.01)
        for fid in (0, 1, 2):  # frames 0-2 lost to overflow when 3-5 opened
            closed += j.add("disparity", fid, "d", now=0.1)  # late: ignored
        for part in ("disparity", "heatmap", "uon", "fpht"):
            closed += j.add(part, 4, part, now=0.1)
        closed += j.add("disparity", 5, "d", now=0.1)
        closed += j.expire(now=1.0)
        ids = [c.frame_id for c in closed]
        assert sorted(ids) == list(range(6)) and len(ids) == 6
        by_id = {c.frame_id: c for c in closed}
        assert [by_id[i].reason for i in range(3)] == ["overflow"] * 3
        assert by_id[4].complete and by_id[4].reason == "complete"
        assert by_id[5].missing == ["heatmap", "uon", "fpht"] and by_id[5].reason == "deadline"
        assert by_id[3].missing == ["disparity", "heatmap", "uon", "fpht"]
        assert j.late == 3 and len(j) == 0

    def test_deadline_counts_from_the_first_part(self):
        j = FrameJoin(("a", "b"), deadline_s=0.1)
        assert j.add("a", 1, "x", now=0.0) == []
        assert j.expire(now=0.09) == []
        assert [c.frame_id for c in j.expire(now=0.1)] == [1]

    def test_a_discarded_frame_has_no_outcome_and_ignores_its_late_parts(self):
        j = FrameJoin(("a", "b"), deadline_s=0.1, optional=("camera",))
        j.add("camera", 1, "c", now=0.0)
        j.add("camera", 2, "c", now=0.0)
        j.add("a", 2, "x", now=0.0)
        assert j.discard(1, unless=("a", "b")) and len(j) == 1
        assert not j.discard(2, unless=("a", "b"))  # a detector's part has come: it stays
        assert j.discard(3)  # not open yet: its parts are ignored when they come
        assert j.add("a", 3, "x", now=0.01) == [] and j.add("b", 1, "y", now=0.01) == []
        assert [c.frame_id for c in j.expire(now=1.0)] == [2] and j.late == 2
        assert not j.discard(2)  # closed already: nothing to forget

    def test_unknown_part_is_refused(self):
        with pytest.raises(ValueError, match="unknown part"):
            FrameJoin(("a",), 0.1).add("z", 1, None, now=0.0)
