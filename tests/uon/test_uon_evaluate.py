"""Quick evaluation and the stixel-setting sweep on hand-made frames with known answers."""

import numpy as np
import pytest

from services.camera.laf import FrameRef, write_frame
from services.common.geometry import LAF_CAMERA_2048
from services.uon.evaluate import UonTally, data_sets, evaluate, main, sweep
from services.uon.labels import labels_from_classes

W, H = 256, 128
CAM = LAF_CAMERA_2048.scaled(W)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """Two frames: a red block obstacle (instance 2001) on a grey road, and one with a red block
    *labelled* free space (a painted patch the colour oracle wrongly calls an obstacle)."""
    root = tmp_path_factory.mktemp("laf")
    for k in range(2):
        img = np.zeros((H, W, 3), np.uint8)
        img[64:] = 100
        img[90:100, 64:80] = (255, 0, 0)
        labels = np.zeros((H, W), np.uint8)
        labels[64:] = 1
        inst = np.zeros((H, W), np.int32)
        if k == 0:
            labels[90:100, 64:80] = 2
            inst[90:100, 64:80] = 2001
        disp = np.full((H, W), 4.0, np.float32)
        write_frame(root, "test", FrameRef("hand", 0, k), left=img, right=img, camera=CAM, disparity=disp,
                    labels=labels, instances=inst)
    return root


def test_evaluate_counts_detections_and_false_positives(folder, oracle_model):
    res = evaluate(str(oracle_model), str(folder), "test", input_width=W, threads=1, progress=False)
    assert res["frames"] == 2 and res["instances"] == 1
    assert res["detection_rate"] == 1.0
    assert res["fp_per_frame"] == 1.0  # two stixels (8 px each) on the 16 px painted patch, over 2 frames
    assert res["frames_with_fp_pct"] == 50.0
    assert res["iou_background"] == pytest.approx(1.0)


def test_several_folders_are_pooled_into_one_set_of_figures(folder, oracle_model, tmp_path, capsys):
    """The same two frames named twice (as DIR and as DIR:SPLIT) count four frames with the same rates;
    the command does the same and refuses a sweep over several folders."""
    one = evaluate(str(oracle_model), str(folder), "test", input_width=W, threads=1, progress=False)
    both = evaluate(str(oracle_model), [str(folder), f"{folder}:test"], "test", input_width=W, threads=1,
                    progress=False)
    assert both["frames"] == 4 and both["instances"] == 2
    for key in ("detection_rate", "fp_per_frame", "ap_obstacle_vs_free", "fpr_at_95_tpr"):
        assert both[key] == pytest.approx(one[key]), key
    assert both["data"] == [f"{folder}:test", f"{folder}:test"]
    assert data_sets(["a/b", "a/b:val", "c:d/e"], "test") == [("a/b", "test"), ("a/b", "val"), ("c:d/e", "test")]
    assert main(["--model", str(oracle_model), "--data", str(folder), f"{folder}:test", "--input-width", str(W),
                 "--threads", "1"]) == 0
    printed = capsys.readouterr().out
    assert '"frames": 4' in printed
    with pytest.raises(SystemExit):
        main(["--model", str(oracle_model), "--data", str(folder), str(folder), "--sweep"])


def test_sweep_held_out_frames_only(folder, oracle_model):
    rows = sweep(str(oracle_model), str(folder), "test", held_out_every=2, input_width=W, threads=1,
                 min_confidence=(0.0,), min_rows=(1, 11), obstacle_fraction=(0.5,), progress=False)
    assert [r["instances"] for r in rows] == [0, 0]  # only frame index 1 (the painted patch) is held out
    # the patch is 10 rows tall: stixels of at least 11 rows leave nothing
    assert rows[0]["fp_per_frame"] == 2.0 and rows[1]["fp_per_frame"] == 0.0


def test_pixel_figures_known_values():
    tally = UonTally()
    labels = np.array([[1, 1, 2, 2]], np.uint8)  # free, free, obstacle, obstacle
    probs = np.zeros((3, 1, 4), np.float32)
    probs[1] = [[0.1, 0.6, 0.9, 0.8]]
    probs[0] = 1 - probs[1]
    tally.add_pixels(probs, labels)
    s = tally.summary()
    # ranking: 0.9 (obst), 0.8 (obst), 0.6 (free), 0.1 (free): perfect separation
    assert s["ap_obstacle_vs_free"] == pytest.approx(1.0)
    assert s["iou_free_space"] == pytest.approx(0.5) and s["iou_obstacle"] == pytest.approx(2 / 3)


def test_pixel_figures_refuse_mismatched_shapes():
    with pytest.raises(ValueError, match="do not match"):
        UonTally().add_pixels(np.zeros((3, 2, 4), np.float32), np.ones((1, 4), np.uint8))


def test_object_figures_use_the_ignore_band_of_the_metric():
    classes = np.zeros((20, 40), np.uint8)
    classes[10:14, 10:14] = 1
    inst = np.zeros_like(classes, dtype=np.int32)
    inst[10:14, 10:14] = 2001
    cols = {"u": np.array([16]), "width": np.array([4]), "v_top": np.array([10]), "v_bottom": np.array([13])}
    labels = labels_from_classes(classes)
    far, near = UonTally(), UonTally()
    far.add_objects(labels, inst, 0, cols)
    near.add_objects(labels, inst, 6, cols)  # the stixel lies within 6 px of the obstacle
    assert far.summary()["fp_per_frame"] == 1 and near.summary()["fp_per_frame"] == 0
    assert far.summary()["instances"] == 1 and far.summary()["detection_rate"] == 0.0


def test_labels_from_classes_round_trip():
    from services.uon.labels import classes_from_labels

    classes = np.array([[0, 1, 2, 1]], np.uint8)
    assert classes_from_labels(labels_from_classes(classes)).tolist() == classes.tolist()
    with pytest.raises(ValueError, match="class indices"):
        labels_from_classes(np.array([[3]], np.uint8))
