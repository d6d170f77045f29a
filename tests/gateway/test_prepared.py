"""Read bodies encoded once per update, and one broadcaster framing each event once for every viewer."""

from __future__ import annotations

import asyncio
import threading

import orjson

from services.gateway.broadcast import Broadcaster
from services.gateway.prepared import Prepared


def test_a_body_is_encoded_once_per_version_however_often_it_is_read():
    now, version, builds = [0.0], [1], []

    def build():
        builds.append(version[0])
        return {"v": version[0], "inf": float("inf")}

    p = Prepared(build, lambda: version[0], max_age_s=1.0, min_age_s=0.1, clock=lambda: now[0])
    first = p.get()
    assert orjson.loads(first) == {"v": 1, "inf": None}
    for _ in range(100):
        assert p.get() is first  # the same bytes object: nothing re-encoded
    version[0] = 2
    assert p.get() is first  # within min_age_s an update waits (bursts coalesce)
    now[0] = 0.2
    assert orjson.loads(p.get())["v"] == 2 and builds == [1, 2]
    now[0] = 1.5  # no update, but older than max_age_s: rebuilt for the time-derived fields
    p.get()
    assert builds == [1, 2, 2] and p.builds == 3


def test_one_event_is_framed_once_and_every_viewer_gets_those_bytes():
    hub = Broadcaster(depth=4)

    async def scenario():
        cursors = [hub.join() for _ in range(50)]
        threading.Thread(target=hub.publish, args=("detections", b'{"frame_id":7}')).start()
        assert await hub.wait(5.0)
        got = [hub.since(c) for c in cursors]
        frames = {id(f[0][0]) for f in got}
        assert len(frames) == 1 and got[0][0][0] == b'event: detections\ndata: {"frame_id":7}\n\n'
        assert hub.published == 1
        # a viewer further behind than the ring skips to the oldest event kept, counted
        slow = got[0][1]
        for i in range(6):
            hub.publish("e", str(i).encode())
        await asyncio.sleep(0.05)  # the appends run on the loop
        frames, _ = hub.since(slow)
        assert [f.split(b"data: ")[1] for f in frames] == [b"2\n\n", b"3\n\n", b"4\n\n", b"5\n\n"]
        assert hub.skipped == 2
        for _ in cursors:
            hub.leave()

    asyncio.run(scenario())
    assert hub.viewers == 0
    hub.publish("status", b"{}")  # nobody watches: dropped without touching the (closed) loop
    assert hub.published == 7
