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
from services.stereo.sgm import to_grey
from tests.conftest import wait_for

pytestmark = pytest.mark.integration


def _collect(session, name="camera.stereo", cls=m.StereoFrame):
    got: list = []
    lock = threading.Lock()

    def on_frame(sample):
        with lock:
            got.append(decode(sample.payload.to_bytes(), cls))

    return got, session.declare_subscriber(streams.key("ego", name), on_frame)


def test_laf_folder_is_published_in_order_with_ground_truth_apart(tmp_path, router, procs, session):
    cam = LAF_CAMERA_2048.scaled(128)
    rng = np.random.default_rng(0)
    for i in range(3):
        img = rng.integers(0, 255, (cam.height, cam.width, 3), dtype=np.uint8)
        labels = np.ones((cam.height, cam.width), np.uint8)
        write_frame(tmp_path / "laf", "test", FrameRef("scene", 1, i), left=img, right=img, camera=cam,
                    labels=labels, instances=np.zeros_like(labels, dtype=np.int32))
    got, sub = _collect(session)
    truths, tsub = _collect(session, "camera.truth", m.CameraTruth)
    infos, isub = _collect(session, "camera.frame", m.FrameInfo)
    try:
        procs.lostcargo("camera", "service", "camera", "--connect", router, "--source", f"laf:{tmp_path / 'laf'}:test",
                        "--rate", "20", "--loop", env={"LOSTCARGO_STATE_DIR": str(tmp_path / "state")})
        wait_for(lambda: len(got) >= 8 and len(truths) >= 8 and len(infos) >= 8, timeout=30,
                 what="8 camera frames, truths and announcements")
    finally:
        for s in (sub, tsub, isub):
            s.undeclare()
    ids = [f.header.frame_id for f in got]
    assert ids == list(range(ids[0], ids[0] + len(ids)))
    sources = [f.header.source for f in got[:6]]
    assert len(set(sources)) == 3  # looping over the three frames
    assert got[0].camera.width == 128
    # both images come in colour by default (FPHT tests chroma, services/fpht/chroma.py)
    assert got[0].left.shape == got[0].right.shape == (cam.height, cam.width, 3)
    np.testing.assert_array_equal(got[0].right, got[0].left)  # left == right here
    by_id = {t.header.frame_id: t for t in truths}
    common = [f for f in got if f.header.frame_id in by_id]
    assert common and all(by_id[f.header.frame_id].header == f.header for f in common)
    assert by_id[common[0].header.frame_id].labels.shape == (cam.height, cam.width)
    assert {i.header.frame_id for i in infos} & set(ids)
    # decoded once into the frame cache, memory-mapped afterwards
    assert list((tmp_path / "state" / "frame-cache").rglob("*.left.npy"))


def test_ground_truth_is_not_published_without_a_subscriber_or_when_off(tmp_path, router, procs, session):
    cam = LAF_CAMERA_2048.scaled(64)
    img = np.zeros((cam.height, cam.width, 3), np.uint8)
    labels = np.ones((cam.height, cam.width), np.uint8)
    write_frame(tmp_path / "laf", "test", FrameRef("scene", 1, 0), left=img, right=img, camera=cam,
                labels=labels, instances=np.zeros_like(labels, dtype=np.int32))
    statuses: list = []

    def on_status(sample):
        statuses.append(decode(sample.payload.to_bytes(), m.Status))

    ssub = session.declare_subscriber(streams.pattern("ego", "status", service="camera"), on_status)
    try:
        procs.lostcargo("camera", "service", "camera", "--connect", router, "--source", f"laf:{tmp_path / 'laf'}:test",
                        "--rate", "20", "--loop", "--set", "right_grey=true",
                        env={"LOSTCARGO_STATE_DIR": str(tmp_path / "state")})
        wait_for(lambda: any(s.frames_out >= 5 for s in statuses), timeout=30, what="5 frames published")
        got, sub = _collect(session)
        wait_for(lambda: got, timeout=10, what="a frame")
        sub.undeclare()
    finally:
        ssub.undeclare()
    # grey when asked for, exactly as the matchers make it grey (left == right here)
    assert got[0].right.shape == (cam.height, cam.width)
    np.testing.assert_array_equal(got[0].right, to_grey(np.asarray(got[0].left)))
    last = statuses[-1].extra
    assert "camera.truth" not in last["bytes_out"] and last["bytes_out"]["camera.frame"] > 0
    # the truth PNGs were never decoded: nobody subscribed to camera.truth
    cache = tmp_path / "state" / "frame-cache"
    assert list(cache.rglob("*.left.npy")) and list(cache.rglob("*.right_grey.npy"))
    assert not list(cache.rglob("*.labels.*")) and not list(cache.rglob("*.instances.*"))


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
    assert got[0].left.shape == got[0].right.shape == (64, 128, 3)
    assert (tmp_path / "synth-cache").is_dir()


def test_the_ego_mask_travels_with_every_frame_and_a_wrong_one_is_a_clear_error(tmp_path, router, procs, session):
    import json

    import cv2

    cam = LAF_CAMERA_2048.scaled(64)
    img = np.zeros((cam.height, cam.width, 3), np.uint8)
    write_frame(tmp_path / "laf", "test", FrameRef("scene", 1, 0), left=img, right=img, camera=cam)
    hood = json.dumps({"polygon": [[0, 0.75], [1, 0.75], [1, 1], [0, 1]]})
    got, sub = _collect(session)
    try:
        procs.lostcargo("camera", "service", "camera", "--connect", router, "--source", f"laf:{tmp_path / 'laf'}:test",
                        "--rate", "20", "--loop", "--set", f"ego_mask={hood}",
                        env={"LOSTCARGO_STATE_DIR": str(tmp_path / "state")})
        wait_for(lambda: got, timeout=30, what="a frame with its ego mask")
    finally:
        sub.undeclare()
    cells = np.asarray(got[0].ego_mask)
    assert cells.shape == m.ego_cells_shape(cam.width, cam.height)
    assert cells[-1].all() and not cells[0].any()  # the hood's bottom rows, nothing at the top
    # a mask image of another size than the camera's images: named, counted, the process stays up
    wrong = tmp_path / "hood.png"
    cv2.imwrite(str(wrong), np.zeros((10, 20), np.uint8))
    statuses: list = []
    ssub = session.declare_subscriber(streams.pattern("ego", "status", service="camera"),
                                      lambda s: statuses.append(decode(s.payload.to_bytes(), m.Status)))
    try:
        proc = procs.lostcargo("camera2", "service", "camera", "--connect", router, "--source",
                               f"laf:{tmp_path / 'laf'}:test", "--rate", "20", "--loop",
                               "--set", f"ego_mask={json.dumps({'image': str(wrong)})}",
                               env={"LOSTCARGO_STATE_DIR": str(tmp_path / "state2")})
        wait_for(lambda: any(s.errors for s in statuses), timeout=30, what="a counted error")
    finally:
        ssub.undeclare()
    assert proc.poll() is None
    assert any("20x10" in line for line in procs.log("camera2").splitlines())
