"""Join of a node's inputs by frame, with a deadline (no bus, no clock of its own).

The one pairing helper of the services: fusion joins four channels, uon its heat maps with their
disparities, fpht its stereo frames with their disparities. Frames are keyed by any hashable
(the nodes use ``(source, frame_id)``).

A frame opens when its first message arrives (usually the camera header) and closes when every
expected part is there or ``deadline_s`` after it opened, whichever is first; when more than
``max_pending`` frames are open the oldest is closed early. Each opened frame is closed exactly
once, so every camera frame leads to one outcome downstream (a fused frame or a drop record), or
is discarded because an earlier stage already gave it one (:meth:`FrameJoin.discard`).

Example:
    >>> j = FrameJoin(("a", "b"), deadline_s=0.1)
    >>> j.add("a", 7, "A", now=0.0)
    []
    >>> [(c.frame_id, c.missing) for c in j.add("b", 7, "B", now=0.01)]
    [(7, [])]
    >>> _ = j.add("a", 8, "A", now=0.02)
    >>> [(c.frame_id, c.missing, c.reason) for c in j.expire(now=0.5)]
    [(8, ['b'], 'deadline')]
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any


@dataclass
class ClosedFrame:
    frame_id: Any  # the key the frame was joined under
    parts: dict[str, Any]
    missing: list[str]
    reason: str  # "complete" | "deadline" | "overflow"
    opened_at: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.missing


class FrameJoin:
    def __init__(self, parts: tuple[str, ...], deadline_s: float, max_pending: int = 32,
                 optional: tuple[str, ...] = ()) -> None:
        """``parts``: the names a complete frame needs; ``optional``: names also collected (e.g. the
        camera header) that are never reported missing."""
        if deadline_s < 0:  # 0: nothing waits; a frame closes at the next add or expire
            raise ValueError(f"deadline_s must be >= 0, got {deadline_s}")
        if max_pending < 1:
            raise ValueError(f"max_pending must be >= 1, got {max_pending}")
        self.parts = tuple(parts)
        self.optional = tuple(optional)
        self.deadline_s = deadline_s
        self.max_pending = max_pending
        self._open: OrderedDict[Any, tuple[float, dict[str, Any]]] = OrderedDict()
        self._closed_ids: OrderedDict[Any, None] = OrderedDict()  # late arrivals for these are ignored
        self.late = 0  # messages that came after their frame closed

    def __len__(self) -> int:
        return len(self._open)

    def add(self, part: str, frame_id: Any, msg: Any, now: float) -> list[ClosedFrame]:
        """Record ``msg`` as ``part`` of ``frame_id``; returns the frames this closes (possibly none)."""
        if part not in self.parts and part not in self.optional:
            raise ValueError(f"unknown part {part!r}; expected one of {self.parts + self.optional}")
        closed = self.expire(now)
        if frame_id in self._closed_ids:
            self.late += 1
            return closed
        if frame_id not in self._open:
            self._open[frame_id] = (now, {})
        opened, got = self._open[frame_id]
        got[part] = msg  # a repeated part replaces the earlier one (newest wins)
        if all(p in got for p in self.parts):
            closed.append(self._close(frame_id, "complete"))
        while len(self._open) > self.max_pending:
            closed.append(self._close(next(iter(self._open)), "overflow"))
        return closed

    def expire(self, now: float) -> list[ClosedFrame]:
        """Close every frame whose deadline has passed."""
        out = []
        while self._open:
            fid, (opened, _) = next(iter(self._open.items()))
            if now - opened < self.deadline_s:
                break
            out.append(self._close(fid, "deadline"))
        return out

    def discard(self, frame_id: Any, unless: tuple[str, ...] = ()) -> bool:
        """Forget ``frame_id`` without an outcome, because another stage has already accounted for
        it (e.g. stereo skipped it, with a drop record): it is not closed, and parts arriving for
        it later are ignored like late ones. A frame that already holds one of the parts named in
        ``unless`` stays open. Returns whether it was discarded."""
        if frame_id in self._open:
            if any(p in self._open[frame_id][1] for p in unless):
                return False
            del self._open[frame_id]
        elif frame_id in self._closed_ids:
            return False
        self._closed_ids[frame_id] = None
        while len(self._closed_ids) > 4 * self.max_pending:
            self._closed_ids.popitem(last=False)
        return True

    def flush(self) -> list[ClosedFrame]:
        """Close everything still open (at shutdown)."""
        return [self._close(fid, "deadline") for fid in list(self._open)]

    def _close(self, frame_id: Any, reason: str) -> ClosedFrame:
        opened, got = self._open.pop(frame_id)
        self._closed_ids[frame_id] = None
        while len(self._closed_ids) > 4 * self.max_pending:
            self._closed_ids.popitem(last=False)
        missing = [p for p in self.parts if p not in got]
        return ClosedFrame(frame_id, got, missing, "complete" if not missing else reason, opened)
