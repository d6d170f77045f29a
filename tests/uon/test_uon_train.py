"""Training on tiny rendered scenes: the loss goes down; the command checkpoints, resumes, exports."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from services.camera.laf import FrameRef, LafDataset, write_frame  # noqa: E402
from services.camera.synth.render import render  # noqa: E402
from services.camera.synth.scene import simple_scene  # noqa: E402
from services.cli import main  # noqa: E402
from services.common.geometry import LAF_CAMERA_2048  # noqa: E402
from services.uon.data import CropSampler, frame_from_arrays  # noqa: E402
from services.uon.inference import load_checked  # noqa: E402
from services.uon.labels import BACKGROUND, FREE, OBSTACLE, classes_from_labels  # noqa: E402
from services.uon.nets import build  # noqa: E402
from services.uon.train import TrainOptions, class_weights, fit  # noqa: E402

W, H = 256, 128


def _scene(k: int):
    obstacles = [dict(shape="box", distance_m=7.0 + 2 * k, lateral_m=-0.8 + 0.8 * k, width_m=0.6,
                      height_m=0.4, depth_m=0.4, color=(0.7, 0.15, 0.1))]
    return render(simple_scene(obstacles=obstacles, seed=k), LAF_CAMERA_2048.scaled(W), seed=k)


@pytest.fixture(scope="module")
def rendered():
    return [_scene(k) for k in range(3)]


@pytest.fixture(scope="module")
def dataset(rendered, tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    for k, r in enumerate(rendered):
        write_frame(root, "train", FrameRef("tiny", 0, k), left=r.left, right=r.right, camera=r.camera,
                    disparity=r.disparity, labels=r.labels, instances=r.instances)
    return root


def test_label_mapping_follows_uon_classes(rendered):
    r = rendered[0]
    cls = classes_from_labels(r.labels)
    assert (cls[r.labels == 0] == BACKGROUND).all()
    assert (cls[r.labels == 1] == FREE).all()
    assert (cls[r.labels >= 2] == OBSTACLE).all() and (cls == OBSTACLE).any()


def test_crops_centre_on_obstacles(rendered):
    frames = [frame_from_arrays(r.left, r.labels, r.instances) for r in rendered]
    sampler = CropSampler(frames, (64, 96), seed=0)
    sampler.aug.p_obstacle = 1.0
    x, y = sampler.batch(16)
    assert x.shape == (16, 3, 64, 96) and x.dtype == np.float32 and y.shape == (16, 64, 96)
    assert 0 <= x.min() and x.max() <= 255
    assert sum((yi == OBSTACLE).any() for yi in y) >= 14  # (scale jitter may cut an edge case)


def test_a_few_steps_lower_the_loss(rendered):
    frames = [frame_from_arrays(r.left, r.labels, r.instances) for r in rendered]
    opts = TrainOptions(arch="fast", width=8, epochs=1, steps_per_epoch=40, batch_size=4, crop_h=64, crop_w=128,
                        lr=5e-3, warmup_steps=5, threads=2, progress=False, device="cpu")
    x, y = CropSampler(frames, (64, 128), seed=99).batch(8)
    x, y = torch.from_numpy(x), torch.from_numpy(y)
    weights = class_weights(opts.obstacle_weight)

    def loss_of(net):
        net.train()  # batch statistics: comparable before and after
        with torch.no_grad():
            return float(torch.nn.functional.cross_entropy(net(x), y, weight=weights))

    torch.manual_seed(opts.seed)
    before = loss_of(build("fast", 8))  # fit() builds the same initial weights from the same seed
    net, state = fit(frames[:2], frames[2:], opts)
    after = loss_of(net)
    assert after < 0.7 * before, (before, after)
    h = state["history"][0]
    assert {"iou_obstacle", "ap_obstacle_vs_free", "detection_rate", "fp_per_frame"} <= set(h)


def test_train_command_checkpoints_resumes_and_exports(dataset, tmp_path):
    out = tmp_path / "uon.onnx"
    ck = tmp_path / "ck"
    common = ["train", "--data", str(dataset), "--out", str(out), "--width", "4", "--steps-per-epoch", "3",
              "--batch-size", "2", "--crop", "64", "96", "--image-width", str(W), "--checkpoints", str(ck),
              "--threads", "1", "--no-progress", "--device", "cpu", "--val-every", "3"]
    assert main(common + ["--epochs", "1"]) == 0
    assert (ck / "last.pt").exists() and (ck / "best.pt").exists()
    assert len(json.loads((ck / "history.json").read_text())) == 1
    assert main(common + ["--epochs", "2", "--resume"]) == 0
    hist = json.loads((ck / "history.json").read_text())
    assert [h["epoch"] for h in hist] == [1, 2] and hist[1]["steps"] == 6
    # the small checkpoint beside the ONNX file continues training (cumulative steps)
    assert (tmp_path / "uon.pt").exists()
    assert main(common + ["--epochs", "3", "--resume", str(tmp_path / "uon.pt")]) == 0
    hist = json.loads((ck / "history.json").read_text())
    assert [h["epoch"] for h in hist] == [1, 2, 3] and hist[2]["steps"] == 9
    model = load_checked(out)
    assert model.metadata["arch"] == "fast"
    assert model.predict(np.zeros((H, W, 3), np.uint8)).shape == (3, H, W)


def test_resume_into_a_new_folder_without_a_better_epoch_exports_the_last(dataset, tmp_path):
    """A run resumed from the small checkpoint keeps the earlier best score; when none of its epochs
    beats it, its folder has no best.pt and the last checkpoint is exported (and copied beside --out)."""
    import torch
    common = ["train", "--data", str(dataset), "--width", "4", "--steps-per-epoch", "2", "--batch-size", "1",
              "--crop", "32", "64", "--image-width", str(W), "--threads", "1", "--no-progress", "--device", "cpu",
              "--val-every", "3"]
    assert main(common + ["--out", str(tmp_path / "a.onnx"), "--checkpoints", str(tmp_path / "ck1"), "--epochs", "1"]) == 0
    small = torch.load(tmp_path / "a.pt", map_location="cpu", weights_only=False)
    small["best_score"] = 2.0  # above any AP
    torch.save(small, tmp_path / "a.pt")
    out = tmp_path / "b.onnx"
    assert main(common + ["--out", str(out), "--checkpoints", str(tmp_path / "ck2"), "--epochs", "2",
                          "--resume", str(tmp_path / "a.pt")]) == 0
    assert not (tmp_path / "ck2" / "best.pt").exists()
    assert load_checked(out).metadata["epoch"] in ("2", 2)
    assert torch.load(tmp_path / "b.pt", map_location="cpu", weights_only=False)["step"] == 4


def test_resume_refuses_another_architecture(dataset, tmp_path):
    ck = tmp_path / "ck"
    base = ["train", "--data", str(dataset), "--out", str(tmp_path / "m.onnx"), "--steps-per-epoch", "1",
            "--batch-size", "1", "--crop", "32", "64", "--image-width", str(W), "--checkpoints", str(ck),
            "--no-progress", "--epochs", "1", "--device", "cpu", "--threads", "1"]
    assert main(base + ["--width", "4"]) == 0
    with pytest.raises(ValueError, match="width"):
        main(base + ["--width", "8", "--resume", "--epochs", "2"])


def test_training_never_reads_the_test_split(rendered, tmp_path):
    # a folder holding only a test split is refused: the loader asks for the train split alone
    r = rendered[0]
    write_frame(tmp_path, "test", FrameRef("t", 0, 0), left=r.left, right=r.right, camera=r.camera,
                labels=r.labels, instances=r.instances)
    assert len(LafDataset(tmp_path, "test")) == 1
    with pytest.raises(ValueError, match="leftImg8bit/train"):
        main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "m.onnx"), "--no-progress",
              "--checkpoints", str(tmp_path / "ck")])


def test_export_blends_two_checkpoints_of_one_network(dataset, tmp_path):
    """`--export-only B --blend-from A --blend-alpha x` exports (1 − x)·A + x·B: x 0 is A's network, x 1 B's,
    x 0.5 their mean weights; another width is refused."""
    from services.uon.train import blend_weights

    common = ["train", "--data", str(dataset), "--width", "4", "--steps-per-epoch", "2", "--batch-size", "1",
              "--crop", "32", "64", "--image-width", str(W), "--threads", "1", "--no-progress", "--device", "cpu",
              "--val-every", "3", "--epochs", "1"]
    for name, seed in (("a", "0"), ("b", "1")):
        assert main(common + ["--out", str(tmp_path / f"{name}.onnx"), "--checkpoints", str(tmp_path / name),
                              "--seed", seed]) == 0
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    image = np.random.default_rng(3).integers(0, 255, (H, W, 3), dtype=np.uint8)
    outs = {}
    for alpha in (0.0, 0.5, 1.0):
        out = tmp_path / f"blend{alpha}.onnx"
        assert main(["train", "--data", str(dataset), "--export-only", str(b), "--blend-from", str(a),
                     "--blend-alpha", str(alpha), "--out", str(out)]) == 0
        model = load_checked(out)
        assert model.metadata["blend"]["alpha"] == alpha  # metadata values come back parsed
        outs[alpha] = model.predict(image)
    np.testing.assert_allclose(outs[0.0], load_checked(tmp_path / "a.onnx").predict(image), atol=1e-5)
    np.testing.assert_allclose(outs[1.0], load_checked(tmp_path / "b.onnx").predict(image), atol=1e-5)
    assert np.abs(outs[0.5] - outs[0.0]).max() > 1e-3 and np.abs(outs[0.5] - outs[1.0]).max() > 1e-3
    sa = torch.load(a, map_location="cpu", weights_only=False)["model"]
    sb = torch.load(b, map_location="cpu", weights_only=False)["model"]
    mid = blend_weights(sa, sb, 0.5)
    key = next(k for k, v in sb.items() if v.is_floating_point() and v.numel() > 1)
    torch.testing.assert_close(mid[key], (sa[key] + sb[key]) / 2)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        blend_weights(sa, sb, 1.5)
    assert main(common + ["--out", str(tmp_path / "w8.onnx"), "--checkpoints", str(tmp_path / "w8"),
                          "--width", "8"]) == 0
    with pytest.raises(ValueError, match="width"):
        main(["train", "--data", str(dataset), "--export-only", str(tmp_path / "w8.pt"), "--blend-from", str(a),
              "--out", str(tmp_path / "bad.onnx")])


def test_select_on_held_out_folders_picks_the_exported_epoch(dataset, tmp_path):
    """With --select-on every epoch is scored on the named folders through the service's path; the best
    epoch (pixel AP) is kept as selected.pt and exported; a test split is refused before any training."""
    ck = tmp_path / "ck"
    out = tmp_path / "sel.onnx"
    common = ["train", "--data", str(dataset), "--width", "4", "--steps-per-epoch", "2", "--batch-size", "1",
              "--crop", "32", "64", "--image-width", str(W), "--threads", "1", "--no-progress", "--device", "cpu",
              "--val-every", "3", "--checkpoints", str(ck), "--out", str(out)]
    assert main(common + ["--epochs", "2", "--select-on", f"{dataset}:train"]) == 0
    hist = json.loads((ck / "history.json").read_text())
    aps = [h["select_ap"] for h in hist]
    assert len(aps) == 2 and all(0.0 <= a <= 1.0 for a in aps) and all("select_fpr_at_95_tpr" in h for h in hist)
    picked = int(np.argmax(aps)) + 1
    assert torch.load(ck / "selected.pt", map_location="cpu", weights_only=False)["epoch"] == picked
    assert load_checked(out).metadata["epoch"] in (picked, str(picked))
    with pytest.raises(ValueError, match="test split"):
        main(common + ["--epochs", "3", "--select-on", f"{dataset}:test"])
    assert len(json.loads((ck / "history.json").read_text())) == 2  # refused before training
