"""The decoded-frame cache: the same arrays as the PNGs, memory-mapped, decoded again when a source changes."""

from __future__ import annotations

import os
import threading

import numpy as np

from services.camera.decoded import DecodedFrames, wanted_arrays
from services.camera.laf import FrameRef, LafDataset, write_frame
from services.camera.sources import stereo_message, truth_message
from services.common.geometry import LAF_CAMERA_2048
from services.stereo.sgm import pair_to_grey

CAM = LAF_CAMERA_2048.scaled(96)


def _folder(root, n=2, seed=0):
    rng = np.random.default_rng(seed)
    for i in range(n):
        left = rng.integers(0, 255, (CAM.height, CAM.width, 3), dtype=np.uint8)
        right = rng.integers(0, 255, (CAM.height, CAM.width, 3), dtype=np.uint8)
        labels = np.ones((CAM.height, CAM.width), np.uint8)
        labels[10:20, 30:40] = 2
        instances = np.where(labels == 2, 2001, 0).astype(np.int32)
        write_frame(root, "test", FrameRef("s", 1, i), left=left, right=right, camera=CAM, labels=labels,
                    instances=instances, disparity=np.full((CAM.height, CAM.width), 4.25, np.float32))
    return LafDataset(root, "test")


def test_cached_frames_equal_the_decoded_pngs_and_are_memory_maps(tmp_path):
    ds = _folder(tmp_path / "laf")
    cache = DecodedFrames(ds, tmp_path / "cache")
    ref = ds.frames()[1]
    png = ds.load(ref)
    for _ in range(2):  # first decodes, then maps
        got = cache.load(ref, right_grey=True, truth=True)
        assert isinstance(got.left, np.memmap) and isinstance(got.right, np.memmap)
        np.testing.assert_array_equal(got.left, png.left)
        # grey exactly as the matchers make it grey: SGM and FPHT see the same pixels
        np.testing.assert_array_equal(got.right, pair_to_grey(png.left, png.right)[1])
        np.testing.assert_array_equal(got.labels, png.labels)
        np.testing.assert_array_equal(got.instances, png.instances)
        np.testing.assert_array_equal(got.disparity, png.disparity)
        assert got.camera == png.camera
    colour = cache.load(ref, right_grey=False, truth=False)
    np.testing.assert_array_equal(colour.right, png.right)
    assert colour.labels is None
    msg = stereo_message(got, 3, 5)
    assert msg.right.shape == (CAM.height, CAM.width)
    assert truth_message(got, msg.header).header == msg.header


def test_the_pixels_are_decoded_ahead_and_the_truth_only_on_use(tmp_path):
    ds = _folder(tmp_path / "laf", n=3)
    cache = DecodedFrames(ds, tmp_path / "cache")
    pixels = wanted_arrays(right_grey=True, truth=False)
    cache.fill(ds.frames, pixels, threading.Event())
    assert all(cache.complete(r, pixels) for r in ds.frames())
    assert not any(cache.complete(r, ("labels",)) for r in ds.frames())
    cache.load(ds.frames()[0], right_grey=True, truth=True)
    assert cache.complete(ds.frames()[0], ("labels", "instances", "disparity"))


def test_a_changed_source_is_decoded_again(tmp_path):
    ds = _folder(tmp_path / "laf", n=1)
    ref = ds.frames()[0]
    DecodedFrames(ds, tmp_path / "cache").load(ref, right_grey=True, truth=False)
    _folder(tmp_path / "laf", n=1, seed=5)  # new pixels under the same names
    path = tmp_path / "laf" / "leftImg8bit" / "test" / "s" / f"{ref.stem}_leftImg8bit.png"
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a visibly newer file even on coarse clocks
    fresh = DecodedFrames(ds, tmp_path / "cache").load(ref, right_grey=True, truth=False)
    np.testing.assert_array_equal(fresh.left, ds.load(ref).left)


def test_a_frame_without_truth_files_loads_without_truth(tmp_path):
    root = tmp_path / "laf"
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    write_frame(root, "test", FrameRef("s", 1, 0), left=img, right=img, camera=CAM)
    ds = LafDataset(root, "test")
    cache = DecodedFrames(ds, tmp_path / "cache")
    for _ in range(2):
        got = cache.load(ds.frames()[0], right_grey=True, truth=True)
        assert got.labels is None and got.instances is None and got.disparity is None
        assert truth_message(got, stereo_message(got, 0, 0).header) is None


def test_an_unusable_cache_falls_back_to_the_pngs(tmp_path):
    from services.camera.config import CameraConfig
    from services.camera.sources import LafSource

    _folder(tmp_path / "laf", n=2)
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache folder should be")
    cfg = CameraConfig(source=f"laf:{tmp_path / 'laf'}:test", frame_cache_dir=str(blocker), right_grey=True)
    src = LafSource(f"{tmp_path / 'laf'}:test", cfg)
    try:
        frame = src.load(0, truth=True)
        assert src.decoded is None  # given up, with a warning
        png = LafDataset(tmp_path / "laf", "test").load(src.refs[0])
        np.testing.assert_array_equal(frame.left, png.left)
        np.testing.assert_array_equal(frame.right, pair_to_grey(png.left, png.right)[1])
        np.testing.assert_array_equal(frame.labels, png.labels)
        assert src.done
    finally:
        src.close()


def test_the_cache_of_a_folder_that_is_gone_is_removed(tmp_path):
    import shutil

    kept, gone = _folder(tmp_path / "kept", n=1), _folder(tmp_path / "gone", n=1)
    DecodedFrames(gone, tmp_path / "cache").load(gone.frames()[0], right_grey=True, truth=False)
    old = DecodedFrames(gone, tmp_path / "cache").dir
    assert old.is_dir()
    shutil.rmtree(tmp_path / "gone")
    DecodedFrames(kept, tmp_path / "cache").load(kept.frames()[0], right_grey=True, truth=False)
    assert not old.exists() and len(list((tmp_path / "cache").iterdir())) == 1
