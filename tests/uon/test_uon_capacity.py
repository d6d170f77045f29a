"""Networks side by side (services.uon.capacity): held-out AP beside the time of one heat map."""

import json

import numpy as np
import pytest
import torch

from services.camera.laf import FrameRef, write_frame
from services.common.geometry import LAF_CAMERA_2048
from services.common.groups import parse_group
from services.uon.capacity import compare, main, parameters
from services.uon.export import export_onnx
from services.uon.nets import build, count_parameters

W, H = 256, 128
CAM = LAF_CAMERA_2048.scaled(W)


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """Two val frames with a red block obstacle on a grey road; the same folder also has a test split."""
    root = tmp_path_factory.mktemp("laf")
    for split in ("val", "test"):
        for k in range(2):
            img = np.zeros((H, W, 3), np.uint8)
            img[64:] = 100
            img[90:100, 64 + 40 * k:80 + 40 * k] = (255, 0, 0)
            labels = np.zeros((H, W), np.uint8)
            labels[64:] = 1
            labels[90:100, 64 + 40 * k:80 + 40 * k] = 2
            inst = np.where(labels == 2, 2001, 0).astype(np.int32)
            write_frame(root, split, FrameRef("hand", 0, k), left=img, right=img, camera=CAM,
                        disparity=np.full((H, W), 4.0, np.float32), labels=labels, instances=inst)
    return root


@pytest.fixture(scope="module")
def narrow_and_wide(tmp_path_factory):
    out = tmp_path_factory.mktemp("nets")
    torch.manual_seed(0)
    return [export_onnx(build("fast", w).eval(), out / f"w{w}.onnx") for w in (4, 8)]


def test_the_oracle_ranks_above_a_random_network_and_every_model_is_timed(held_out, oracle_model,
                                                                           narrow_and_wide):
    random4 = str(narrow_and_wide[0])
    doc = compare([str(oracle_model), random4], {"B": [str(held_out)]}, repeats=2, progress=False)
    oracle, random = doc["models"]
    assert oracle["B"]["frames"] == 2 and random["B"]["frames"] == 2
    # the colour oracle calls exactly the red blocks obstacles: every obstacle pixel above every road pixel
    assert oracle["B"]["pixel_ap"] == pytest.approx(1.0)
    assert random["B"]["pixel_ap"] < oracle["B"]["pixel_ap"]
    for row in doc["models"]:
        assert row["cpu_ms"] > 0 and row["wall_ms"] > 0
        assert row["B"]["ap_per_cpu_ms"] == pytest.approx(row["B"]["pixel_ap"] / row["cpu_ms"], rel=1e-3)
    assert doc["timed_on"].endswith(f"{W}x{H}")


def test_parameters_are_counted_from_the_onnx_weights(narrow_and_wide):
    narrow, wide = (parameters(p) for p in narrow_and_wide)
    assert wide > 2 * narrow  # channels ×2: most weights ×4
    # the exported graph's weights: the network's, batch norms folded into their convolutions
    assert 0.8 * count_parameters(build("fast", 4)) <= narrow <= count_parameters(build("fast", 4))


def test_a_test_split_and_bad_groups_are_refused(held_out, oracle_model, capsys):
    with pytest.raises(ValueError, match="test split"):
        compare([str(oracle_model)], {"B": [f"{held_out}:test"]}, progress=False)
    with pytest.raises(ValueError, match="NAME=DIR"):
        parse_group("no-equals-sign", "DIR")
    with pytest.raises(ValueError, match="no such model"):
        compare([str(held_out / "missing.onnx")], {"B": [str(held_out)]}, progress=False)
    assert main(["--model", str(oracle_model), "--group", f"B={held_out}:test"]) == 2
    assert "test split" in capsys.readouterr().err


def test_the_command_prints_json_and_a_table(held_out, oracle_model, tmp_path, capsys):
    out = tmp_path / "cap.json"
    assert main(["--model", str(oracle_model), "--group", f"B={held_out}", "--repeats", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| model | parameters | CPU ms |" in printed
    assert json.loads(out.read_text())["models"][0]["B"]["pixel_ap"] == pytest.approx(1.0)


def test_models_can_be_timed_alone(held_out, oracle_model, narrow_and_wide, capsys):
    doc = compare([str(oracle_model), str(narrow_and_wide[1])], {}, repeats=1, time_on=str(held_out))
    assert [set(r) for r in doc["models"]] == [{"model", "parameters", "cpu_ms", "wall_ms"}] * 2
    assert main(["--model", str(oracle_model), "--time-on", str(held_out), "--repeats", "1"]) == 0
    assert "| model | parameters | CPU ms | wall ms |\n" in capsys.readouterr().out
    with pytest.raises(ValueError, match="a group"):
        compare([str(oracle_model)], {})
