"""The bus and the service runtime, exercised with real processes on a real zenoh router."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from proto import messages as m
from proto import streams
from proto.schema import decode, encode
from tests.conftest import wait_for

pytestmark = pytest.mark.integration


def test_200_full_size_stereo_frames_arrive_in_order(router, procs, session):
    got: list[int] = []
    sizes: list[tuple] = []
    lock = threading.Lock()

    def on_frame(sample):
        f = decode(sample.payload.to_bytes(), m.StereoFrame)
        with lock:
            got.append(f.header.frame_id)
            sizes.append(f.left.shape)

    sub = session.declare_subscriber(streams.key("ego", "camera.stereo"), on_frame)
    try:
        publisher = procs.start("publisher", "-m", "services.bench.bus_peer", "--connect", router, "--frames", "200")
        wait_for(lambda: len(got) >= 200, timeout=60, what="200 frames")
        # it sends exactly 200 and exits: whatever it sent more would have come by then
        wait_for(lambda: publisher.poll() is not None, timeout=30, what="the publisher to exit")
    finally:
        sub.undeclare()
    assert got == list(range(200))
    assert set(sizes) == {(512, 1024, 3)}


def _statuses(session, service: str):
    seen: list[m.Status] = []

    def on_status(sample):
        seen.append(decode(sample.payload.to_bytes(), m.Status))

    sub = session.declare_subscriber(streams.pattern("ego", "status", service=service), on_status)
    return seen, sub


def _frame(fid: int) -> m.StereoFrame:
    img = np.zeros((8, 16, 3), np.uint8)
    cam = m.CameraModel(fx=10.0, fy=10.0, u0=8.0, v0=4.0, baseline_m=0.2, height_m=1.2, pitch_rad=0.0, width=16, height=8)
    return m.StereoFrame(header=m.Header("t", fid, time.time_ns()), camera=cam, left=img, right=img)


def test_garbage_is_counted_and_the_service_keeps_serving(router, procs, session):
    seen, sub = _statuses(session, "echo")
    drops: list[m.FrameDropped] = []
    dsub = session.declare_subscriber(streams.pattern("ego", "dropped"),
                                      lambda s: drops.append(decode(s.payload.to_bytes(), m.FrameDropped)))
    proc = procs.start("echo", "-m", "tests.common.echo_service", "--connect", router)
    try:
        wait_for(lambda: seen, timeout=20, what="first status")
        key = streams.key("ego", "camera.stereo")
        pub = session.declare_publisher(key)
        rng = np.random.default_rng(3)
        for i in range(30):
            pub.put(bytes(rng.integers(0, 256, int(rng.integers(0, 400)), dtype=np.uint8)))
        pub.put(encode(m.FrameDropped(m.Header("t", 1, 1), "x", "wrong type on this key")))
        pub.put(encode(_frame(41)))
        wait_for(lambda: any(d.header.frame_id == 41 for d in drops), timeout=10, what="real frame after garbage")

        def accounted(st: m.Status) -> int:
            # a message is either judged (a bad_message error) or overwritten in the newest-wins
            # queue by a later one (skipped) when the node falls behind the burst
            bad = sum(v for k, v in st.errors.items() if k.startswith("bad_message."))
            return bad + int(st.extra.get("skipped", {}).get("camera.stereo", 0))

        wait_for(lambda: accounted(seen[-1]) >= 31, timeout=5, what="every message counted in status")
        assert proc.poll() is None, procs.log("echo")
        assert accounted(seen[-1]) == 31
        # the wrong-type message is among the newest two: the queue (depth 4) never overwrites it
        assert seen[-1].errors.get("bad_message.type", 0) == 1
        assert seen[-1].frames_in >= 1
    finally:
        sub.undeclare()
        dsub.undeclare()


def _query(session, service: str, update: m.ConfigUpdate | None) -> list[m.ConfigAck]:
    key = streams.key("ego", "config", service=service)
    replies = session.get(key, payload=encode(update) if update else None, timeout=5.0)
    return [decode(r.ok.payload.to_bytes(), m.ConfigAck) for r in replies if r.ok is not None]


def test_config_is_applied_whole_or_not_at_all(router, procs, session):
    seen, sub = _statuses(session, "echo")
    procs.start("echo", "-m", "tests.common.echo_service", "--connect", router)
    try:
        wait_for(lambda: seen, timeout=20, what="first status")
        (current,) = _query(session, "echo", None)
        assert current.config["gain"] == 1.0

        (ack,) = _query(session, "echo", m.ConfigUpdate("echo", 1, {"gain": 2.5}, "r1"))
        assert ack.accepted and ack.config["gain"] == 2.5 and ack.request_id == "r1"

        (bad,) = _query(session, "echo", m.ConfigUpdate("echo", 2, {"gain": 99.0}, "r2"))
        assert not bad.accepted and "gain" in bad.error and bad.config["gain"] == 2.5

        (refused,) = _query(session, "echo", m.ConfigUpdate("echo", 3, {"gain": 7.0}, "r3"))
        assert not refused.accepted and "refused by the node" in refused.error and refused.config["gain"] == 2.5

        wait_for(lambda: seen[-1].config_revision == 1, timeout=5, what="revision 1 in status")
    finally:
        sub.undeclare()


def test_liveliness_token_appears_and_goes(router, procs, session):
    events: list[tuple[str, str]] = []
    sub = session.liveliness().declare_subscriber(
        streams.pattern("ego", "alive", service="echo"), lambda s: events.append((str(s.kind), str(s.key_expr))))
    try:
        proc = procs.start("echo", "-m", "tests.common.echo_service", "--connect", router)
        wait_for(lambda: any("PUT" in k for k, _ in events), timeout=20, what="liveliness put")
        proc.terminate()
        proc.wait(timeout=10)
        assert proc.returncode == 0, procs.log("echo")
        wait_for(lambda: any("DELETE" in k for k, _ in events), timeout=10, what="liveliness delete")
        assert events[0][1] == streams.key("ego", "alive", service="echo", instance="t1")
    finally:
        sub.undeclare()
