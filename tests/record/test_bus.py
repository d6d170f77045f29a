"""`lostcargo record` and `lostcargo replay` as real processes on a real zenoh router."""

from __future__ import annotations

import signal
import threading

import pytest
import zenoh
from mcap.reader import make_reader

from proto import messages as m
from proto.schema import decode, encode
from services.record.reader import open_recording, stereo_frames
from services.record.writer import Recorder, part_path
from tests.conftest import wait_for
from tests.record import frames

pytestmark = pytest.mark.integration


def _publishers(session, names):
    pubs = {n: session.declare_publisher(frames.key(n), congestion_control=zenoh.CongestionControl.BLOCK)
            for n in names}
    wait_for(lambda: all(p.matching_status.matching for p in pubs.values()), timeout=30, what="recorder subscribed")
    return pubs


def test_recorded_traffic_comes_back_byte_for_byte(router, procs, session, tmp_path):
    out = tmp_path / "drive.mcap"
    rec = procs.lostcargo("record", "record", str(out), "--connect", router, "--duration", "6", "--no-progress")
    pubs = _publishers(session, ["camera.stereo", "camera.truth", "fusion.stixels"])
    sent = frames.traffic(12)
    for name, _, payload in sent:
        pubs[name].put(payload)
    assert rec.wait(timeout=60) == 0, procs.log("record")
    assert "wrote" in procs.log("record")
    with open_recording(out) as r:
        got = [(msg.stream, msg.key, msg.payload) for msg in r.messages()]
    for name in ("camera.stereo", "camera.truth", "fusion.stixels"):
        assert [(k, p) for s, k, p in got if s == name] == [(k, p) for s, k, p in sent if s == name]
    assert [f.header.frame_id for f in stereo_frames(out)] == list(range(12))
    with open(out, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/foxglove/camera/left", "/foxglove/fusion/stixels", frames.key("camera.stereo")} <= topics


def test_ctrl_c_leaves_a_complete_file(router, procs, session, tmp_path):
    out = tmp_path / "interrupted.mcap"
    rec = procs.lostcargo("record", "record", str(out), "--connect", router, "--streams", "camera.stereo")
    pub = _publishers(session, ["camera.stereo"])["camera.stereo"]
    stop = threading.Event()

    def feed():  # traffic keeps flowing while the recorder is interrupted
        fid = 0
        while not stop.is_set():
            pub.put(encode(frames.stereo(fid)))
            fid += 1
            stop.wait(0.02)

    feeder = threading.Thread(target=feed)
    feeder.start()
    try:
        wait_for(lambda: part_path(out).exists() and part_path(out).stat().st_size > 200_000, timeout=30,
                 what="recording under way")
        rec.send_signal(signal.SIGINT)
        assert rec.wait(timeout=30) == 0, procs.log("record")
    finally:
        stop.set()
        feeder.join()
    assert out.exists() and not part_path(out).exists()
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    ids = [f.header.frame_id for f in stereo_frames(out)]
    assert ids and ids == list(range(ids[0], ids[0] + len(ids)))


def test_replay_publishes_the_original_frames(router, procs, session, tmp_path):
    path = tmp_path / "recorded.mcap"
    ids = [40, 41, 42, 43, 44, 45, 46, 47]
    sent = [encode(frames.stereo(i)) for i in ids]
    with Recorder(path, "ego") as r:
        for i, payload in enumerate(sent):
            r.add("camera.stereo", frames.key("camera.stereo"), payload, 5_000_000_000 + i * 10_000_000)
        r.add("fusion.stixels", frames.key("fusion.stixels"), encode(frames.stixels(40)), 5_000_000_000)
    got: list[bytes] = []
    lock = threading.Lock()

    def on_frame(sample):
        with lock:
            got.append(sample.payload.to_bytes())

    sub = session.declare_subscriber(frames.key("camera.stereo"), on_frame)
    try:
        replay = procs.lostcargo("replay", "replay", str(path), "--connect", router, "--rate", "0",
                                 "--streams", "camera.stereo", "--no-progress")
        assert replay.wait(timeout=60) == 0, procs.log("replay")
        wait_for(lambda: len(got) >= len(ids), timeout=10, what="replayed frames")
    finally:
        sub.undeclare()
    assert got == sent
    assert [decode(p, m.StereoFrame).header.frame_id for p in got] == ids
    assert "published 8 of 8 messages of camera.stereo" in procs.log("replay")
