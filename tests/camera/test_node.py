"""The camera process on a real bus: Lost and Found folders and the synthetic render-ahead cache."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from proto import messages as m
from proto import streams
from proto.schema import decode
from services.camera.laf import FrameRef, write_frame
from services.common.geometry import LAF_CAMERA_2048
from tests.conftest import wait_for

pytestmark = pytest.mark.integration


def _collect(session):
    got: list[m.StereoFrame] = []
    lock = threading.Lock()

    def on_frame(sample):
        with lock:
            got.append(decode(sample.payload.to_bytes(), m.StereoFrame))

    return got, session.declare_subscriber(streams.key("ego", "camera.stereo"), on_frame)


def test_laf_folder_is_published_in_order_with_ground_truth(tmp_path, router, procs, session):
    cam = LAF_CAMERA_2048.scaled(128)
    rng = np.random.default_rng(0)
    for i in range(3):
        img = rng.integers(0, 255, (cam.height, cam.width, 3), dtype=np.uint8)
        labels = np.ones((cam.height, cam.width), np.uint8)
        write_frame(tmp_path / "laf", "test", FrameRef("scene", 1, i), left=img, right=img, camera=cam,
                    labels=labels, instances=np.zeros_like(labels, dtype=np.int32))
    got, sub = _collect(session)
    try:
        procs.lostcargo("camera", "service", "camera", "--connect", router, "--source", f"laf:{tmp_path / 'laf'}:test",
                        "--rate", "20", "--loop")
        wait_for(lambda: len(got) >= 8, timeout=30, what="8 camera frames")
    finally:
        sub.undeclare()
    ids = [f.header.frame_id for f in got]
    assert ids == list(range(ids[0], ids[0] + len(ids)))
    sources = [f.header.source for f in got[:6]]
    assert len(set(sources)) == 3  # looping over the three frames
    assert got[0].ground_truth is not None and got[0].ground_truth.labels.shape == (cam.height, cam.width)
    assert got[0].camera.width == 128


def test_missing_folder_is_a_clear_startup_error(tmp_path, procs, router):
    proc = procs.lostcargo("camera", "service", "camera", "--connect", router, "--source", f"laf:{tmp_path}/nope")
    proc.wait(timeout=30)
    assert proc.returncode != 0
    assert "nope" in procs.log("camera")


def test_synthetic_frames_are_rendered_ahead_and_loop(tmp_path, router, procs, session):
    got, sub = _collect(session)
    try:
        procs.lostcargo("camera", "service", "camera", "--connect", router, "--set", "synth_frames=2",
                        "--set", "synth_width=128", "--set", "synth_height=64", "--rate", "20",
                        env={"LOSTCARGO_STATE_DIR": str(tmp_path)})
        wait_for(lambda: len(got) >= 6, timeout=120, what="6 synthetic frames")
    finally:
        sub.undeclare()
    assert got[0].left.shape == (64, 128, 3)
    assert got[0].ground_truth is not None
    assert (tmp_path / "synth-cache").is_dir()
