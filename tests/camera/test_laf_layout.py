"""Reader and writer of the Lost and Found layout, and `lostcargo synth` writing it."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.camera import synth_command
from services.camera.laf import (FrameRef, LafDataset, LafError, decode_disparity, encode_disparity, frame_paths,
                                 write_frame)
from services.camera.synth.render import render
from services.camera.synth.scene import PALETTES, simple_scene
from services.common.geometry import LAF_CAMERA_2048

CAM = LAF_CAMERA_2048.scaled(256)


@pytest.fixture(scope="module")
def rendered():
    spec = simple_scene(obstacles=[dict(shape="box", distance_m=10, lateral_m=0.0, width_m=0.4, height_m=0.3,
                                        depth_m=0.3),
                                   dict(shape="cone", distance_m=14, lateral_m=1.0, width_m=0.3, height_m=0.5,
                                        depth_m=0.3)])
    return render(spec, CAM, noise_sigma=1.0, seed=5)


class TestRoundTrip:
    def test_reader_returns_what_was_written(self, tmp_path, rendered):
        r = rendered
        ref = FrameRef("01_Some_Street", 3, 120)
        write_frame(tmp_path, "test", ref, left=r.left, right=r.right, camera=CAM, disparity=r.disparity,
                    labels=r.labels, instances=r.instances, objects=r.objects)
        ds = LafDataset(tmp_path, "test")
        assert ds.frames() == [ref]
        f = ds.load(ref)
        np.testing.assert_array_equal(f.left, r.left)
        np.testing.assert_array_equal(f.right, r.right)
        np.testing.assert_array_equal(f.labels, r.labels)
        np.testing.assert_array_equal(f.instances, r.instances)
        assert f.instances.dtype == np.int32 and f.labels.dtype == np.uint8 and f.disparity.dtype == np.float32
        np.testing.assert_array_equal(f.disparity > 0, r.disparity > 0)
        assert np.abs(f.disparity - r.disparity).max() <= 1 / 512 + 1e-6
        assert f.objects == json.loads(json.dumps(r.objects))
        for a, b in zip(dataclasses.astuple(f.camera), dataclasses.astuple(CAM)):
            assert a == pytest.approx(b)
        # the truth derived by the reader agrees with the renderer's exact list
        gts = f.instances_gt()
        assert [g.instance_id for g in gts] == [o["instance_id"] for o in r.objects]
        for g, o in zip(gts, r.objects):
            assert list(g.bbox) == o["bbox"] and g.pixels == o["pixels"]
            assert g.distance_m == pytest.approx(o["gt_distance_m"], rel=0.01)

    def test_disparity_encoding(self):
        d = np.array([[0.0, 0.001, 1.0, 100.25, 255.9]], np.float32)
        p = encode_disparity(d)
        assert p.dtype == np.uint16 and p[0, 0] == 0 and p[0, 2] == 257
        back = decode_disparity(p)
        assert (back[0, 1:] > 0).all()  # a tiny valid disparity stays valid (1/256 px)
        assert back[0, 1] == pytest.approx(1 / 256)
        assert np.abs(back - d)[0, 2:].max() <= 1 / 512 + 1e-6
        with pytest.raises(ValueError, match="disparity above"):
            encode_disparity(np.array([300.0]))


def _foreign_folder(root: Path, *, w=128, h=64, sixteen=False, with_right=True, label_size=None):
    """A folder written the way the real Lost and Found is (no objects JSON, 2048-wide intrinsics)."""
    stem = "04_Maurener_Weg_8_000002_000140"
    scene = "04_Maurener_Weg_8"
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    for side, ok in (("left", True), ("right", with_right)):
        if not ok:
            continue
        mod = f"{side}Img16bit" if sixteen else f"{side}Img8bit"
        d = root / mod / "test" / scene
        d.mkdir(parents=True)
        data = img.astype(np.uint16) << 4 if sixteen else img  # 12-bit data in 16-bit files
        cv2.imwrite(str(d / f"{stem}_{mod}.png"), data)
    d = root / "gtCoarse" / "test" / scene
    d.mkdir(parents=True)
    lh, lw = label_size or (h, w)
    labels = np.ones((lh, lw), np.uint8)
    labels[10:20, 30:40] = 7
    inst = labels.astype(np.uint16)
    inst[10:20, 30:40] = 7001
    cv2.imwrite(str(d / f"{stem}_gtCoarse_labelIds.png"), labels)
    cv2.imwrite(str(d / f"{stem}_gtCoarse_instanceIds.png"), inst)
    d = root / "disparity" / "test" / scene
    d.mkdir(parents=True)
    disp = np.full((h, w), 0, np.uint16)
    disp[10:20, 30:40] = 4 * 256 + 1
    cv2.imwrite(str(d / f"{stem}_disparity.png"), disp)
    d = root / "camera" / "test" / scene
    d.mkdir(parents=True)
    doc = {"extrinsic": {"baseline": 0.21, "pitch": 0.04, "roll": 0.0, "yaw": 0.0, "x": 1.7, "y": 0.1, "z": 1.2},
           "intrinsic": {"fx": 2262.5, "fy": 2265.3, "u0": 1096.98, "v0": 513.13}}
    (d / f"{stem}_camera.json").write_text(json.dumps(doc))
    return FrameRef(scene, 2, 140)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(min_value=1 / 256, max_value=255.0, allow_nan=False), min_size=1, max_size=20))
def test_disparity_encoding_property(values):
    d = np.asarray(values, np.float32)
    back = decode_disparity(encode_disparity(d))
    assert (back > 0).all() and np.abs(back - d).max() <= 1 / 512 + 1e-5


class TestForeignFolder:
    def test_loads_real_layout_without_objects(self, tmp_path):
        ref = _foreign_folder(tmp_path)
        ds = LafDataset(tmp_path)  # split defaults to test
        assert ds.frames() == [ref]
        f = ds.load(ref)
        assert f.objects is None and f.left.shape == (64, 128, 3)
        # intrinsics of the 2048×1024 original, scaled to the 128-wide images
        assert f.camera.width == 128 and f.camera.fx == pytest.approx(2262.5 / 16)
        assert f.camera.u0 == pytest.approx(1096.98 / 16)
        (g,) = f.instances_gt()
        assert (g.instance_id, g.class_id, g.pixels, g.bbox) == (7001, 7, 100, (30, 10, 39, 19))
        assert g.distance_m == pytest.approx(f.camera.fx * 0.21 / 4.0)
        assert set(np.unique(f.instances)) == {0, 7001}

    def test_16bit_images(self, tmp_path):
        ref = _foreign_folder(tmp_path, sixteen=True)
        f = LafDataset(tmp_path).load(ref)
        assert f.left.dtype == np.uint8 and f.left16.dtype == np.uint16
        np.testing.assert_array_equal(f.left, f.left16 >> 4)

    def test_missing_optional_modalities(self, tmp_path):
        ref = _foreign_folder(tmp_path)
        for key in ("disparity", "labels", "instances"):
            frame_paths(tmp_path, "test", ref)[key].unlink()
        f = LafDataset(tmp_path).load(ref)
        assert f.disparity is None and f.labels is None and f.instances is None and f.instances_gt() == []

    def test_missing_right_image_names_the_file(self, tmp_path):
        ref = _foreign_folder(tmp_path, with_right=False)
        with pytest.raises(LafError, match="rightImg8bit.png"):
            LafDataset(tmp_path).load(ref)

    def test_mismatched_size_names_the_file(self, tmp_path):
        ref = _foreign_folder(tmp_path, label_size=(32, 64))
        with pytest.raises(LafError, match="gtCoarse_labelIds.png is 64x32"):
            LafDataset(tmp_path).load(ref)

    def test_missing_camera_names_the_file(self, tmp_path):
        ref = _foreign_folder(tmp_path)
        frame_paths(tmp_path, "test", ref)["camera"].unlink()
        with pytest.raises(LafError, match="camera.json"):
            LafDataset(tmp_path).load(ref)

    def test_stem_not_matching_its_folder(self, tmp_path):
        ref = _foreign_folder(tmp_path)
        src = frame_paths(tmp_path, "test", ref)["left"]
        src.rename(src.with_name("other_000002_000140_leftImg8bit.png"))
        with pytest.raises(LafError, match="other_000002_000140_leftImg8bit.png"):
            LafDataset(tmp_path).frames()

    def test_not_a_layout(self, tmp_path):
        with pytest.raises(LafError, match="leftImg8bit/test"):
            LafDataset(tmp_path)


def _synth(out: Path, split: str, frames: int, seed: int = 0, start: int = 0) -> None:
    p = argparse.ArgumentParser()
    synth_command.add_arguments(p)
    args = p.parse_args(["--out", str(out), "--split", split, "--frames", str(frames), "--seed", str(seed),
                         "--width", "128", "--workers", "1", "--start", str(start), "--frames-per-scene", "2"])
    assert synth_command.run(args) == 0


def _digest(root: Path) -> dict[str, str]:
    return {str(f.relative_to(root)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(root.rglob("*")) if f.is_file()}


class TestSynthCommand:
    def test_same_seed_same_bytes(self, tmp_path):
        _synth(tmp_path / "a", "train", 3)
        _synth(tmp_path / "b", "train", 3)
        da, db = _digest(tmp_path / "a"), _digest(tmp_path / "b")
        assert da == db and len(da) == 3 * 7
        _synth(tmp_path / "c", "train", 3, seed=1)
        assert set(_digest(tmp_path / "c").values()).isdisjoint(
            v for k, v in da.items() if k.endswith(".png") and "gtCoarse" not in k)

    def test_layout_readable(self, tmp_path):
        _synth(tmp_path, "test", 3)
        ds = LafDataset(tmp_path, "test")
        refs = ds.frames()
        assert [r.frame for r in refs] == [0, 1, 2] and {r.scene for r in refs} == {"synth_s0_000", "synth_s0_001"}
        for ref in refs:
            f = ds.load(ref)
            assert f.left.shape == (64, 128, 3) and f.camera.width == 128
            assert [o["instance_id"] for o in f.objects] == [g.instance_id for g in f.instances_gt()]
        # frames of one scene share the rig, the next scene has its own jitter
        c = [ds.load(r).camera for r in refs]
        assert c[0] == c[1] and c[0] != c[2]

    def test_resume_skips_present_frames(self, tmp_path):
        _synth(tmp_path, "train", 2)
        before = _digest(tmp_path)
        _synth(tmp_path, "train", 3)  # renders only the third
        after = _digest(tmp_path)
        assert {k: after[k] for k in before} == before and len(after) == len(before) + 7

    def test_seeds_and_palettes_disjoint(self):
        train = {synth_command.frame_seed(s, "train", i) for s in range(3) for i in range(1000)}
        test = {synth_command.frame_seed(s, "test", i) for s in range(3) for i in range(1000)}
        assert train.isdisjoint(test) and len(train) == len(test) == 3000
        for key in PALETTES["train"]:
            assert set(PALETTES["train"][key]).isdisjoint(PALETTES["test"][key])
        with pytest.raises(ValueError):
            synth_command.frame_seed(0, "val", 0)
