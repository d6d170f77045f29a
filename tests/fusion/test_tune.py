"""The fusion tuner's working point and its refusal of the test split."""

import numpy as np

from services.eval.metric import FrameMatch
from services.eval.tally import GtObject, ThresholdSweep
from services.fusion import tune


def _frame(sweep, tp_conf, fp_conf, first_id):
    """One frame: a true positive per entry of ``tp_conf`` (each its own object), FPs with ``fp_conf``."""
    n_tp, n = len(tp_conf), len(tp_conf) + len(fp_conf)
    tp = np.arange(n) < n_tp
    inst = np.where(tp, np.arange(n) + first_id, 0)
    match = FrameMatch(tp=tp, fp=~tp, instance=inst, free_fraction=np.zeros(n), obstacle_fraction=tp * 1.0)
    objs = [GtObject(first_id + i, 20.0, 0.2, 10.0) for i in range(n_tp)]
    sweep.add(match, np.asarray(list(tp_conf) + list(fp_conf)), objs)


def test_within_fp_is_the_lowest_threshold_within_the_fp_budget():
    sweep = ThresholdSweep()
    _frame(sweep, [0.95, 0.5], [0.9, 0.3], 1)
    _frame(sweep, [0.85], [0.8], 10)
    row = sweep.within_fp(0.5)  # 2 frames: one false positive allowed
    assert 0.8 < row["p_thresh"] < 0.85  # just above the second highest FP confidence
    assert row["detection_rate"] == 2 / 3 and row["fp_per_frame"] == 0.5 and row["frames_with_fp"] == 0.5
    assert sweep.within_fp(2.0)["detection_rate"] == 1.0  # every FP allowed: threshold 0


def test_tuning_on_the_test_split_is_refused(tmp_path, capsys):
    assert tune.main(["--data", str(tmp_path), "--split", "test"]) == 2
    assert "test split" in capsys.readouterr().err


def test_grid_variants_are_named_by_their_settings():
    v = tune._parse_variants(['clip={"p_clip": 0.1}'], '{"p_fpht_missing": [0.5, 0.3], "duplicates": ["both"]}')
    assert v["defaults"] == {} and v["paper"]["p_fpht_missing"] == 0.5 and v["clip"] == {"p_clip": 0.1}
    assert v["p_fpht_missing=0.3,duplicates=both"] == {"p_fpht_missing": 0.3, "duplicates": "both"}
    assert len(v) == 5
