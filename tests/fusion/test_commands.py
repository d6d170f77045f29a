"""`lostcargo detect` and `lostcargo eval` end to end as processes, with a tiny untrained UON model
(the commands' plumbing and file formats; detection quality is measured by `lostcargo eval` itself)."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from services.camera.laf import FrameRef, write_frame
from services.camera.synth.render import render
from services.camera.synth.scene import simple_scene
from services.common.geometry import LAF_CAMERA_2048
from tests.conftest import REPO

torch = pytest.importorskip("torch")
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    from services.uon.export import export_onnx
    from services.uon.nets import build

    torch.manual_seed(0)
    return export_onnx(build("fast", 4).eval(), tmp_path_factory.mktemp("m") / "tiny.onnx")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("laf")
    cam = LAF_CAMERA_2048.scaled(256)
    for i, dist in enumerate((10.0, 15.0)):
        spec = simple_scene(obstacles=[dict(shape="box", distance_m=dist, lateral_m=0.0, width_m=0.5,
                                            height_m=0.35, depth_m=0.3)])
        r = render(spec, cam, noise_sigma=1.0, seed=i)
        write_frame(root, "test", FrameRef("toy", 0, i), left=r.left, right=r.right, camera=cam,
                    disparity=r.disparity, labels=r.labels, instances=r.instances)
    return root


def lostcargo(*args, timeout=240):
    proc = subprocess.run([sys.executable, "-m", "services.cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_detect_writes_detections_and_overlay(tmp_path, dataset, tiny_model):
    base = dataset / "leftImg8bit" / "test" / "toy" / "toy_000000_000000_leftImg8bit.png"
    right = dataset / "rightImg8bit" / "test" / "toy" / "toy_000000_000000_rightImg8bit.png"
    camera = dataset / "camera" / "test" / "toy" / "toy_000000_000000_camera.json"
    out, overlay = tmp_path / "det.json", tmp_path / "ov.png"
    lostcargo("detect", "--left", base, "--right", right, "--camera", camera, "--model", tiny_model,
              "--out", out, "--overlay", overlay, "--threads", 1, "--width", 256)
    doc = json.loads(out.read_text())
    assert set(doc) == {"stixels", "methods", "timings_ms"}
    assert {"fpht", "uon", "fusion-and", "fusion-or", "fusion-prob"} <= set(doc["methods"])
    assert doc["stixels"] == doc["methods"]["fusion-prob"]
    for row in doc["methods"]["fusion-or"]:
        assert 0 <= row["u"] < 256 and 0 <= row["v_top"] <= row["v_bottom"] < 128  # input pixels
    assert {"stereo", "uon", "fpht", "fusion", "total"} <= set(doc["timings_ms"])
    img = cv2.imread(str(overlay))
    assert img.shape == (128, 256, 3)


def test_detect_names_a_missing_model(tmp_path, dataset):
    base = dataset / "leftImg8bit" / "test" / "toy" / "toy_000000_000000_leftImg8bit.png"
    camera = dataset / "camera" / "test" / "toy" / "toy_000000_000000_camera.json"
    proc = subprocess.run([sys.executable, "-m", "services.cli", "detect", "--left", str(base), "--right", str(base),
                           "--camera", str(camera), "--model", str(tmp_path / "none.onnx")],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "none.onnx" in proc.stderr


def test_eval_writes_the_report(tmp_path, dataset, tiny_model):
    out = tmp_path / "report"
    proc = lostcargo("eval", "--data", dataset, "--split", "test", "--out", out, "--model", tiny_model,
                     "--threads", 1, "--no-progress", "--width", 256)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == 2 and metrics["objects"] == 2 and metrics["split"] == "test"
    assert {"fpht", "uon", "fusion-and", "fusion-or", "fusion-prob"} <= set(metrics["methods"])
    for s in metrics["methods"].values():
        assert 0 <= s["detection_rate"] <= 1 and s["fp_per_frame"] >= 0 and 0 <= s["frames_with_fp"] <= 1
    # the structure of AND and OR holds whatever the detectors saw
    m = metrics["methods"]
    assert m["fusion-and"]["detection_rate"] <= m["fusion-or"]["detection_rate"]
    assert m["fusion-and"]["fp_per_frame"] <= m["fusion-or"]["fp_per_frame"]
    assert m["fusion-or"]["detection_rate"] >= m["fpht"]["detection_rate"]  # OR holds every FPHT stixel
    assert "Fusion-Prob" in (out / "table.md").read_text()
    assert len(metrics["threshold_sweep"]["curve"]) == 21
    # the candidates' cues on disk, combined again as the fusion did, give the report's own sweep
    from services.eval.candidates import load, rescored_sweep
    from services.eval.runner import SWEEP_THRESHOLDS
    from services.fusion.config import FusionConfig
    again = rescored_sweep(load(out), FusionConfig()).curve(SWEEP_THRESHOLDS)
    assert again == metrics["threshold_sweep"]["curve"]
    assert metrics["pixel"]["obstacle_pixels"] > 0
    for png in ("fig4_detection_rate_over_distance", "fig5_detection_rate_over_height", "fig6_detection_rate_vs_fp"):
        assert (out / f"{png}.png").exists()
    assert "fusion-prob" in proc.stdout

    lostcargo("eval", "--data", dataset, "--out", tmp_path / "r2", "--model", tiny_model, "--methods", "uon,fpht",
              "--limit", 1, "--no-progress", "--width", 256, "--paired-with", out)
    m2 = json.loads((tmp_path / "r2" / "metrics.json").read_text())
    assert set(m2["methods"]) == {"uon", "fpht"} and m2["frames"] == 1
    # paired with the first report on the frame both hold: the same code, so no gap and no spread
    paired = m2["paired_with"]["methods"]
    assert set(paired) == {"uon", "fpht"}
    assert all(g["instances"] == 1 and g["instances_there_only"] == 1 and g["gap"] == 0.0
               and g["gap_ci95"] == [0.0, 0.0] for g in paired.values())
    assert "the same 1 instances paired" in (tmp_path / "r2" / "table.md").read_text()


def test_eval_names_a_missing_paired_report_before_it_runs(tmp_path, dataset, tiny_model):
    proc = subprocess.run([sys.executable, "-m", "services.cli", "eval", "--data", str(dataset), "--out",
                           str(tmp_path / "r"), "--model", str(tiny_model), "--paired-with", str(tmp_path / "nowhere")],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "nowhere" in proc.stderr and "no such report" in proc.stderr
    assert not (tmp_path / "r").exists()
