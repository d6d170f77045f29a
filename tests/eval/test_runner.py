"""Tallies, sweep, pixel figures and the report files, on hand-made frames with known answers."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from proto.messages import CameraModel
from services.common.stixels import make_columns
from services.eval.metric import FrameMatch
from services.eval.pixel import PixelTally
from services.eval.runner import Evaluation, FrameResult, gt_objects, run_frames, table_markdown, write_report
from services.eval.tally import GtObject, MethodTally, ThresholdSweep

CAM = CameraModel(fx=229.2, fy=229.2, u0=50.0, v0=20.0, baseline_m=0.2, height_m=1.2, pitch_rad=0.0,
                  width=100, height=60)  # 0.25° ≈ 1 px at this focal length


@dataclass
class Obj:
    instance_id: int
    distance_m: float
    height_m: float
    height_px: float


@dataclass
class Frame:
    labels: np.ndarray
    instances: np.ndarray
    camera: CameraModel
    objs: list

    def instances_gt(self):
        return self.objs


def frame():
    labels = np.zeros((60, 100), np.uint8)
    labels[20:] = 1
    labels[40:50, 40:60] = 2
    labels[40:50, 80:90] = 2
    inst = np.zeros((60, 100), np.int32)
    inst[40:50, 40:60] = 2001
    inst[40:50, 80:90] = 2002
    return Frame(labels, inst, CAM, [Obj(2001, 15.0, 0.3, 10.0), Obj(2002, 45.0, 0.2, 10.0)])


def stixels(*rects, conf=None):
    n = len(rects)
    u, w, t, b = zip(*rects) if n else ((), (), (), ())
    return make_columns(n, u=u, width=w, v_top=t, v_bottom=b, confidence=conf if conf is not None else [1.0] * n)


ON_A = (42, 4, 40, 49)  # true positive on instance 2001
ON_B = (82, 4, 40, 49)  # on 2002
ROAD = (10, 4, 30, 39)  # false positive


def test_table_figures_over_two_frames():
    ev = Evaluation(["fpht", "uon"])
    results = [
        FrameResult(methods={"fpht": stixels(ON_A, ROAD), "uon": stixels(ON_A, ON_B)}),
        FrameResult(methods={"fpht": stixels(), "uon": stixels(ON_B)}),
    ]
    it = iter(results)
    run_frames([frame(), frame()], lambda f: next(it), ev)
    m = ev.metrics("toy", "test")
    assert (m["frames"], m["objects"]) == (2, 4)
    f, u = m["methods"]["fpht"], m["methods"]["uon"]
    assert f["detection_rate"] == 0.25 and f["fp_per_frame"] == 0.5 and f["frames_with_fp"] == 0.5
    assert u["detection_rate"] == 0.75 and u["fp_per_frame"] == 0.0
    # distance bins: the 15 m objects are in 10-20 m, the 45 m ones in 40-50 m
    by = {b["min_m"]: b for b in u["by_distance"]}
    assert by[10.0]["objects"] == 2 and by[10.0]["detection_rate"] == 0.5
    assert by[40.0]["objects"] == 2 and by[40.0]["detection_rate"] == 1.0
    assert by[40.0]["detection_rate_cumulative"] == 0.75
    assert by[40.0]["detection_rate_from"] == 1.0 and by[10.0]["detection_rate_from"] == 0.75
    assert by[50.0]["objects_from"] == 0 and by[50.0]["detection_rate_from"] is None
    assert by[0.0]["detection_rate"] is None


def test_threshold_sweep_decides_detections_and_false_positives():
    sweep = ThresholdSweep()
    m = FrameMatch(tp=np.array([True, True, False]), fp=np.array([False, False, True]),
                   instance=np.array([1, 1, 0]), free_fraction=np.zeros(3), obstacle_fraction=np.zeros(3),
                   detected={1})
    sweep.add(m, np.array([0.4, 0.8, 0.6]), [GtObject(1, 10, 0.1, 5), GtObject(2, 10, 0.1, 5)])
    c = {p["p_thresh"]: p for p in sweep.curve([0.5, 0.7, 0.9])}
    assert c[0.5]["detection_rate"] == 0.5 and c[0.5]["fp_per_frame"] == 1.0
    assert c[0.7]["detection_rate"] == 0.5 and c[0.7]["fp_per_frame"] == 0.0
    assert c[0.9]["detection_rate"] == 0.0 and c[0.9]["frames_with_fp"] == 0.0


def test_prior_sweep_is_the_threshold_sweep_moved_in_log_odds():
    sweep = ThresholdSweep()
    m = FrameMatch(tp=np.array([True, False]), fp=np.array([False, True]), instance=np.array([1, 0]),
                   free_fraction=np.zeros(2), obstacle_fraction=np.zeros(2), detected={1})
    sweep.add(m, np.array([0.6, 0.55]), [GtObject(1, 10, 0.1, 5)])
    # under prior 0.5 neither reaches 0.7; under prior 0.7 the odds triple (x 7/3): 0.6 -> 0.778, 0.55 -> 0.74
    (low,), (high,) = sweep.prior_curve([0.5], 0.7, 0.5), sweep.prior_curve([0.7], 0.7, 0.5)
    assert (low["detection_rate"], low["fp_per_frame"]) == (0.0, 0.0)
    assert (high["detection_rate"], high["fp_per_frame"]) == (1.0, 1.0)
    # prior 0.3 scales the odds by 3/7: 0.6 -> 0.39, below a threshold of 0.5
    assert sweep.prior_curve([0.3], 0.5, 0.5)[0]["detection_rate"] == 0.0


def test_method_tally_counts_frames_without_objects():
    t = MethodTally()
    m = FrameMatch(tp=np.zeros(2, bool), fp=np.ones(2, bool), instance=np.zeros(2, np.int64),
                   free_fraction=np.ones(2), obstacle_fraction=np.zeros(2))
    t.add(m, [])
    s = t.summary()
    assert s["objects"] == 0 and s["fp_per_frame"] == 2.0 and s["frames_with_fp"] == 1.0


def test_detection_interval_resamples_frames():
    """Half the frames find their two objects, half find none: the rate is 0.5 and its interval
    spans it; with ten times the frames the interval is narrower; all found is [1, 1]."""
    def tally(frames, found):
        t = MethodTally()
        for i in range(frames):
            hit = found(i)
            m = FrameMatch(tp=np.array([hit]), fp=np.zeros(1, bool), instance=np.array([1 if hit else 0]),
                           free_fraction=np.zeros(1), obstacle_fraction=np.ones(1), detected={1, 2} if hit else set())
            t.add(m, [GtObject(1, 20.0, 0.2, 10.0), GtObject(2, 40.0, 0.1, 5.0)])
        return t.summary()

    few, many = tally(10, lambda i: i % 2 == 0), tally(100, lambda i: i % 2 == 0)
    (lo, hi), (lo2, hi2) = few["detection_rate_ci95"], many["detection_rate_ci95"]
    assert few["detection_rate"] == 0.5 and lo < 0.5 < hi and lo2 < 0.5 < hi2
    assert hi2 - lo2 < (hi - lo) / 2
    assert tally(5, lambda i: True)["detection_rate_ci95"] == [1.0, 1.0]
    assert MethodTally().summary()["detection_rate_ci95"] is None


def test_paired_gap_pairs_instances_of_the_same_frames(tmp_path):
    """Two reports on the same 20 frames: here finds both objects of every frame, there misses the
    second object of every other frame. The gap is 0.25 with an interval around it; a frame only
    one report holds is left out of the pairs; the table says it in one line."""
    from services.eval.paired import load_report, paired_gap, paired_report

    def report(frames, miss):
        ev = Evaluation(["fpht"])
        for i in range(frames):
            rects = [ON_A] if miss(i) else [ON_A, ON_B]
            ev.add(frame().labels, frame().instances, CAM.fx, gt_objects(frame()),
                   FrameResult(methods={"fpht": stixels(*rects)}), name=f"f{i:02d}")
        return ev.metrics("toy", "test")

    here, there = report(20, lambda i: False), report(21, lambda i: i % 2 == 0)
    g = paired_gap(here, there, "fpht")
    assert g["instances"] == 40 and g["instances_there_only"] == 2 and g["instances_here_only"] == 0
    assert (g["detection_rate"], g["detection_rate_there"], g["gap"]) == (1.0, 0.75, 0.25)
    assert (g["found_here_only"], g["found_there_only"]) == (10, 0)
    lo, hi = g["gap_ci95"]
    assert 0.0 < lo < 0.25 < hi < 0.5
    assert paired_gap(there, there, "fpht")["gap_ci95"] == [0.0, 0.0]
    here["paired_with"] = paired_report(here, there, "there")
    write_report(here, tmp_path)
    assert ("Detection rate here minus there, the same 40 instances paired (frames by name; points, 95 % "
            "interval, frames resampled in both at once): FPHT-Stixels +25.0") in (tmp_path / "table.md").read_text()
    # another style's render of the same scenes is named apart: its frames pair by position
    renamed = {**there, "frame_names": [f"B{n}" for n in there["frame_names"]]}
    g2 = paired_gap(here, renamed, "fpht")
    assert g2["paired_by"] == "position" and g2["gap"] == 0.25 and g2["instances_there_only"] == 2
    assert load_report(tmp_path)["methods"]["fpht"]["instance_hits"][:2] == [[0, 2001, 1], [0, 2002, 1]]
    (tmp_path / "metrics.json").write_text("{")
    with pytest.raises(ValueError, match="not a JSON report"):
        load_report(tmp_path)
    (tmp_path / "metrics.json").write_text(json.dumps({"methods": {"fpht": {"detection_rate": 1.0}}}))
    with pytest.raises(ValueError, match="no per-instance outcomes"):
        load_report(tmp_path / "metrics.json")


class TestPixel:
    def test_average_precision_by_hand(self):
        # scores: obstacle 0.9, free 0.8, obstacle 0.7, free 0.1 -> precision 1 at recall 0.5, 2/3 at recall 1
        acc = PixelTally(bins=10)
        acc.add(np.array([[0.95, 0.85, 0.75, 0.15]]), np.array([[2, 1, 2, 1]], np.uint8))
        s = acc.summary()
        assert s["ap"] == pytest.approx(0.5 * 1.0 + 0.5 * 2 / 3)
        assert s["fpr_at_95_tpr"] == pytest.approx(0.5)

    def test_background_pixels_do_not_count(self):
        acc = PixelTally(bins=10)
        acc.add(np.array([[0.95, 0.99, 0.15]]), np.array([[2, 0, 1]], np.uint8))
        s = acc.summary()
        assert (s["obstacle_pixels"], s["free_space_pixels"]) == (1, 1) and s["ap"] == 1.0

    def test_no_obstacle_pixels_gives_no_figure(self):
        acc = PixelTally()
        acc.add(np.zeros((2, 2)), np.ones((2, 2), np.uint8))
        assert acc.summary()["ap"] is None


def test_report_files(tmp_path):
    ev = Evaluation(["fusion-prob", "fusion-or"])
    score = np.zeros((60, 100), np.float32)
    score[frame().labels >= 2] = 0.9  # every obstacle pixel above every free one
    cands = stixels(ON_A, ROAD, conf=[0.9, 0.4])
    ev.add(frame().labels, frame().instances, CAM.fx, [GtObject(2001, 15.0, 0.3, 10.0)],
           FrameResult(methods={"fusion-prob": stixels(ON_A), "fusion-or": stixels(ON_A, ROAD)},
                       candidates=cands, obstacle_score=score, timings_ms={"fusion": 1.0}))
    files = write_report(ev.metrics("toy", "test"), tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics["methods"]) == {"fusion-prob", "fusion-or"}
    assert metrics["pixel"]["ap"] == pytest.approx(1.0)
    sweep = {c["p_thresh"]: c for c in metrics["threshold_sweep"]["curve"]}
    assert sweep[0.3]["fp_per_frame"] == 1.0 and sweep[0.5]["fp_per_frame"] == 0.0
    table = (tmp_path / "table.md").read_text()
    assert "| Fusion-Prob | ✓ | ✓ | 100.0 | 0.000 | 0.0 | 82.8 | 0.496 | 24.4 |" in table
    assert "| Fusion-OR | ✓ | ✓ | 100.0 | 1.000 | 100.0 |" in table
    assert table.index("Fusion-OR") < table.index("Fusion-Prob")  # the paper's row order
    assert "95 % intervals of the detection rates, frames resampled (bootstrap): Fusion-OR 100–100, Fusion-Prob 100–100 %." in table
    for name in ("fig4_detection_rate_over_distance", "fig5_detection_rate_over_height", "fig6_detection_rate_vs_fp"):
        assert files[name].stat().st_size > 1000


def test_missing_method_result_is_an_error():
    ev = Evaluation(["fpht"])
    with pytest.raises(KeyError, match="fpht"):
        ev.add(frame().labels, frame().instances, CAM.fx, [], FrameResult(methods={}))


def test_fpht_prior_statistics_find_the_crossover():
    from services.eval.prior import FphtPriorTally, crossover

    t = FphtPriorTally()
    cols = make_columns(4, n_points=[2, 3, 12, 20], height_m=[0.03, 0.05, 0.2, 0.3])
    t.add(cols, tp=np.array([False, False, True, True]), fp=np.array([True, True, False, False]))
    s = t.summary()
    assert (s["true_positives"], s["false_positives"]) == (2, 2)
    assert s["points_turn"] == 12.0 and s["height_turn_m"] == 0.2  # first bins holding true positives
    assert crossover(np.array([1.0]), np.array([]), np.array([0.0, 2.0])) is None
