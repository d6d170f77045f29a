"""The fusion's working point from held-out reports in groups, on hand-made threshold sweeps."""

import json

import pytest

from services.fusion.working_point import main, pick, sweep_by_group


def report(tmp_path, name, frames, objects, curve):
    """A report folder whose sweep has (p_thresh, detected, false positives) points."""
    folder = tmp_path / name
    folder.mkdir()
    metrics = {"frames": frames, "objects": objects, "methods": {"fusion-prob": {"detection_rate": 0.0}},
               "threshold_sweep": {"method": "fusion-prob", "curve": [
                   {"p_thresh": t, "detection_rate": d / objects, "fp_per_frame": fp / frames} for t, d, fp in curve]}}
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def test_the_strict_group_decides(tmp_path, capsys):
    """Pooled, the lenient group's frames would allow 0.1 (14 FP in 30 frames); alone, the strict
    group has 0.6 FP per frame there, so 0.3 is the pick."""
    lenient = report(tmp_path, "lenient", 20, 20, [(0.1, 12, 2), (0.3, 11, 2), (0.5, 9, 1)])
    strict = [report(tmp_path, f"strict{i}", 5, 10, [(0.1, 6, 3), (0.3, 5, 2), (0.5, 3, 1)]) for i in range(2)]
    groups = {"lenient": [json.loads((lenient / "metrics.json").read_text())],
              "strict": [json.loads((s / "metrics.json").read_text()) for s in strict]}
    rows = sweep_by_group(groups)
    assert rows[0]["groups"]["strict"] == {"detected": 12, "objects": 20, "false_positives": 6, "frames": 10,
                                           "fp_per_frame": 0.6}
    assert pick(rows, 0.5)["p_thresh"] == 0.3 and pick(rows, 0.5)["detected"] == 21
    assert pick(rows, 0.05) is None
    # equal detections: the threshold with fewer false positives, whatever its order
    tie = [{**rows[1], "p_thresh": 0.2}, {**rows[1], "p_thresh": 0.3,
                                           "groups": {**rows[1]["groups"], "strict": {**rows[1]["groups"]["strict"],
                                                                                      "false_positives": 1}}}]
    assert pick(tie, 0.5)["p_thresh"] == 0.3
    out = tmp_path / "pick.json"
    rc = main(["--group", f"lenient={lenient}", "--group", f"strict={strict[0]},{strict[1]}", "--out", str(out)])
    assert rc == 0 and json.loads(out.read_text())["pick"]["p_thresh"] == 0.3
    assert "p_thresh 0.30:   21 detected" in capsys.readouterr().out
    assert main(["--group", f"strict={strict[0]}", "--fp-max", "0.1"]) == 1


def test_reports_it_cannot_read_are_named(tmp_path, capsys):
    other = report(tmp_path, "other", 5, 5, [(0.2, 1, 0)])
    plain = report(tmp_path, "plain", 5, 5, [(0.1, 1, 0)])
    assert main(["--group", f"a={plain},{other}"]) == 2
    assert "different thresholds" in capsys.readouterr().err
    assert main(["--group", f"a={tmp_path / 'missing'}"]) == 2
    assert "no such report" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--group", "no-equals-sign"])
