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


def candidates_report(tmp_path, name, frames):
    """A report folder holding only candidates.npz: ``frames`` is a list of frames, each a list of
    candidates (p_uon, p_fpht, p_disp, instance or 0 for a false positive); every instance named
    is one ground-truth object of its frame."""
    import numpy as np

    from services.eval.candidates import CandidateLog
    from services.eval.metric import FrameMatch
    from services.eval.tally import GtObject

    folder = tmp_path / name
    folder.mkdir()
    log = CandidateLog()
    for f, cands in enumerate(frames):
        inst = np.array([c[3] for c in cands], np.int64)
        match = FrameMatch(tp=inst > 0, fp=inst == 0, instance=inst, free_fraction=np.zeros(len(cands)),
                           obstacle_fraction=np.zeros(len(cands)))
        objects = [GtObject(int(i), 20.0, 0.2, 10.0) for i in sorted(set(inst[inst > 0].tolist()))]
        log.add(f, {k: [c[j] for c in cands] for j, k in enumerate(("p_uon", "p_fpht", "p_disp"))}, match, objects)
    log.save(folder / "candidates.npz")
    return folder


def test_weights_let_a_strong_fpht_cue_outvote_a_wrong_uon_cue(tmp_path, capsys):
    """Two looks, the same frame in each: two obstacles FPHT is sure of (0.95) that UON calls free
    (0.1), and one false positive UON alone is sure of (0.9; FPHT 0.3, disparity 0.5). With the
    paper's weights the obstacles score 0.68 and the false positive 0.79, so no threshold keeps an
    obstacle without it; weighting UON half and FPHT twice the obstacles score 0.99 and the false
    positive 0.36."""
    frames = [[(0.1, 0.95, 0.5, 1), (0.1, 0.95, 0.5, 2), (0.9, 0.3, 0.5, 0)]]
    a, b = candidates_report(tmp_path, "a", frames), candidates_report(tmp_path, "b", frames)
    out = tmp_path / "pick.json"
    rc = main(["--group", f"A={a}", "--weights", "1,1,1", "--weights", "0.5,2,1", "--fp-max", "0",
               "--check", f"B={b}", "--out", str(out)])
    doc = json.loads(out.read_text())
    assert rc == 0 and doc["weights"] == [0.5, 2.0, 1.0]
    assert doc["pick"]["detected"] == 2 and doc["check"]["detected"] == 2
    assert [c["pick"]["detected"] for c in doc["ranked"]] == [2, 0]
    text = capsys.readouterr().out
    assert "chosen weights 0.5,2,1" in text and "checked at p_thresh" in text


def test_weights_need_candidates_and_three_values(tmp_path, capsys):
    plain = report(tmp_path, "plain", 5, 5, [(0.1, 1, 0)])
    assert main(["--group", f"a={plain}", "--weights", "1,1,1"]) == 2
    assert "candidates.npz not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--group", f"a={plain}", "--weights", "1,1"])


def test_a_pick_must_leave_uon_able_to_report_alone(tmp_path, capsys):
    """UON's weight 0: the obstacle (FPHT 0.95) scores 0.95 and the false positive (FPHT 0.6) 0.6,
    so only a threshold above 0.6 separates them; a UON stixel of 0.95 with FPHT down then scores
    0.5 whatever UON says, so with the default demand no threshold qualifies."""
    a = candidates_report(tmp_path, "a", [[(0.1, 0.95, 0.5, 1), (0.9, 0.6, 0.5, 0)]])
    args = ["--group", f"A={a}", "--weights", "0,1,0", "--fp-max", "0"]
    assert main(args) == 1
    assert "no threshold qualifies" in capsys.readouterr().out
    out = tmp_path / "pick.json"
    assert main(args + ["--uon-alone", "0", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["pick"]["p_thresh"] == 0.65
