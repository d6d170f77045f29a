"""One broadcaster for every /stream viewer.

Each bus event is framed as a server-sent event once, kept in a short ring with a sequence number,
and one wake-up is signalled; every viewer reads the ring from its own cursor. A viewer that falls
further behind than the ring skips to the oldest event still kept (counted), so a slow client never
holds the bus callback nor makes the gateway keep a queue per viewer.
"""

from __future__ import annotations

import asyncio
import collections
import threading


def sse_frame(kind: str, data: bytes) -> bytes:
    """One server-sent event; ``data`` is compact JSON, so it holds no newline."""
    return b"event: " + kind.encode() + b"\ndata: " + data + b"\n\n"


class Broadcaster:
    def __init__(self, depth: int = 64):
        self._ring: collections.deque[tuple[int, bytes]] = collections.deque(maxlen=depth)
        self._seq = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._changed: asyncio.Event | None = None
        self._guard = threading.Lock()
        self.viewers = 0
        self.skipped = 0
        self.published = 0

    # ---- producer side (any thread) --------------------------------------------------------------
    def publish(self, kind: str, data: bytes) -> None:
        loop = self._loop
        if loop is None or self.viewers == 0:
            return  # nobody watches: no framing, no wake-up
        frame = sse_frame(kind, data)
        try:
            loop.call_soon_threadsafe(self._append, frame)
        except RuntimeError:  # the loop is closed: the server is going away
            self._loop = None

    def _append(self, frame: bytes) -> None:
        self._seq += 1
        self._ring.append((self._seq, frame))
        self.published += 1
        changed, self._changed = self._changed, asyncio.Event()
        if changed is not None:
            changed.set()

    # ---- viewer side (the server's event loop) ------------------------------------------------------
    def join(self) -> int:
        """Register a viewer on the running loop; returns its cursor (only newer events are sent)."""
        loop = asyncio.get_running_loop()
        with self._guard:
            if self._loop is not loop:
                self._loop, self._changed = loop, asyncio.Event()
            self.viewers += 1
        return self._seq

    def leave(self) -> None:
        with self._guard:
            self.viewers = max(0, self.viewers - 1)

    def since(self, cursor: int) -> tuple[list[bytes], int]:
        """Frames after ``cursor`` and the new cursor."""
        if not self._ring or self._ring[-1][0] <= cursor:
            return [], cursor
        oldest = self._ring[0][0]
        if oldest > cursor + 1:
            self.skipped += oldest - cursor - 1
        return [f for s, f in self._ring if s > cursor], self._ring[-1][0]

    async def wait(self, timeout: float) -> bool:
        """Until the next event (True) or ``timeout`` (False)."""
        changed = self._changed
        if changed is None:
            await asyncio.sleep(timeout)
            return False
        try:
            await asyncio.wait_for(changed.wait(), timeout)
            return True
        except asyncio.TimeoutError:
            return False
