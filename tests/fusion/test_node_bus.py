"""The fusion process on a real zenoh router: frames in, fused frames and drop records out."""

import threading

import pytest

from proto import messages as m
from proto import streams
from proto.schema import decode, encode
from tests.conftest import wait_for
from tests.fusion.test_frame import messages
from tests.fusion.test_node import STREAM, camera_frame

pytestmark = pytest.mark.integration


def test_fusion_process_joins_frames_and_names_what_is_missing(router, procs, session):
    fused: list[m.StixelFrame] = []
    dropped: list[m.FrameDropped] = []
    status: list[m.Status] = []
    lock = threading.Lock()

    def keep(into, cls):
        def cb(sample):
            with lock:
                into.append(decode(sample.payload.to_bytes(), cls))
        return cb

    subs = [
        session.declare_subscriber(streams.key("ego", "fusion.stixels"), keep(fused, m.StixelFrame)),
        session.declare_subscriber(streams.pattern("ego", "dropped"), keep(dropped, m.FrameDropped)),
        session.declare_subscriber(streams.pattern("ego", "status", service="fusion"), keep(status, m.Status)),
    ]
    pubs = {name: session.declare_publisher(streams.key("ego", name))
            for name in ("camera.frame", *STREAM.values())}
    proc = procs.lostcargo("fusion", "service", "fusion", "--connect", router, "--set", "deadline_ms=300")
    try:
        wait_for(lambda: status, timeout=30, what="fusion status")
        # until routes settle a message can miss the new subscriber: probe with header-only frames
        # (ids from 1000; each one comes back as a drop record) until one does
        probes = iter(range(1000, 10**6))

        def probe_answered():
            pubs["camera.frame"].put(encode(camera_frame(next(probes))))
            with lock:
                return bool(dropped)

        wait_for(probe_answered, timeout=20, interval=0.4, what="a probe's drop record")
        for fid in (10, 11, 12):
            pubs["camera.frame"].put(encode(camera_frame(fid)))
        for part, msg in messages(10).items():
            pubs[STREAM[part]].put(encode(msg))
        for part, msg in messages(11).items():
            if part != "heatmap":
                pubs[STREAM[part]].put(encode(msg))
        # a last header-only frame expires after 10-12: once its drop record is in, whatever
        # fusion would still say about 10-12 has been said
        pubs["camera.frame"].put(encode(camera_frame(13)))
        wait_for(lambda: any(d.header.frame_id == 13 for d in dropped), timeout=10, what="frame 13's drop record")
        assert proc.poll() is None, procs.log("fusion")
        with lock:
            by_id = {f.header.frame_id: f for f in fused}
            assert sorted(by_id) == [10, 11] and len(fused) == 2
            assert not by_id[10].degraded and by_id[10].u.tolist() == [20]
            assert by_id[11].degraded and by_id[11].missing == ["uon.heatmap"]
            assert [(d.header.frame_id, d.stage) for d in dropped if d.header.frame_id < 1000] == \
                [(12, "fusion"), (13, "fusion")]
        wait_for(lambda: status[-1].extra.get("frames", {}).get("complete") == 1
                 and status[-1].extra["frames"]["degraded"] == 1, timeout=5, what="status counts")
    finally:
        for s in subs:
            s.undeclare()
        for p in pubs.values():
            p.undeclare()
