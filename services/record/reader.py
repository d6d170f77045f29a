"""Reading a recording: the API ``lostcargo replay`` and ``lostcargo eval --replay`` use.

:func:`open_recording` checks the file is a complete MCAP holding lostcargo channels of this
build's schema version and raises :class:`RecordingError` (naming the file and what is wrong)
otherwise. :func:`stereo_frames` yields the recorded ``camera.stereo`` frames decoded, in frame
order; :func:`frames_with_truth` joins each to its ``camera.truth`` message. Payloads come back exactly as they were on the bus.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import logging
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.schema import decode
from proto.version import SCHEMA_VERSION
from services.record import channels as ch

log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
# what the mcap library and zstd/lz4 raise on damaged bytes
_DAMAGE = (McapError, EOFError, OSError, struct.error, ValueError, KeyError, RuntimeError)


class RecordingError(ValueError):
    """A file that is not a usable lostcargo recording; the message names the file and the problem."""

    def __init__(self, path: str | Path, problem: str):
        self.path, self.problem = str(path), problem
        super().__init__(f"{path}: {problem}")


@dataclass(frozen=True)
class RecordedChannel:
    topic: str  # the zenoh key it was recorded from
    stream: str
    vehicle: str
    messages: int


@dataclass(frozen=True)
class RecordedMessage:
    stream: str
    key: str
    log_time_ns: int  # when the recorder received it
    publish_time_ns: int  # the capture stamp of its frame when it has one, else log_time_ns
    payload: bytes


class Recording:
    """An open, checked recording. Use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(path, "no such file" if not self.path.exists() else "not a regular file")
        self._file = open(self.path, "rb")
        try:
            self._reader, summary = self._open()
            self.channels = self._our_channels(summary)
        except BaseException:
            self._file.close()
            raise
        stats = summary.statistics
        self.start_ns = stats.message_start_time if stats else 0
        self.end_ns = stats.message_end_time if stats else 0

    def _open(self):
        size = self.path.stat().st_size
        head = self._file.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise RecordingError(self.path, f"not an MCAP file (it starts with {head[:8]!r}, not the MCAP magic)")
        self._file.seek(max(0, size - len(MCAP_MAGIC)))
        if size < 2 * len(MCAP_MAGIC) or self._file.read() != MCAP_MAGIC:
            raise RecordingError(self.path, f"truncated: {size} bytes and no MCAP footer at the end "
                                            "(the recording was cut off before it finished)")
        self._file.seek(0)
        try:
            reader = SeekingReader(self._file, validate_crcs=True)
            summary = reader.get_summary()
        except _DAMAGE as exc:
            raise RecordingError(self.path, f"damaged summary section: {exc}") from None
        if summary is None:
            raise RecordingError(self.path, "has no summary section (not written by lostcargo record)")
        return reader, summary

    def _our_channels(self, summary) -> dict[int, RecordedChannel]:
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        ours: dict[int, RecordedChannel] = {}
        for cid, c in summary.channels.items():
            if c.message_encoding == ch.MESSAGE_ENCODING:
                ours[cid] = self._check_channel(c, counts.get(cid, 0))
        if not ours:
            found = ", ".join(f"{c.topic} [{c.message_encoding}]" for c in summary.channels.values()) or "none"
            raise RecordingError(self.path, f"holds no lostcargo channels (message encoding {ch.MESSAGE_ENCODING!r}); "
                                            f"its channels: {found}")
        return ours

    def _check_channel(self, c: Channel, count: int) -> RecordedChannel:
        name = c.metadata.get("stream", "")
        if name not in streams.STREAMS or streams.stream(name).message is None:
            raise RecordingError(self.path, f"channel {c.topic} names stream {name!r}, which this build does not know")
        version = c.metadata.get("schema_version")
        if version != str(SCHEMA_VERSION):
            raise RecordingError(self.path, f"channel {c.topic} was recorded with schema version {version}; "
                                            f"this build reads version {SCHEMA_VERSION}")
        return RecordedChannel(topic=c.topic, stream=name, vehicle=c.metadata.get("vehicle", ""), messages=count)

    @property
    def streams(self) -> list[str]:
        """Recorded streams, in the order of the table of streams."""
        have = {c.stream for c in self.channels.values()}
        return [s for s in streams.STREAMS if s in have]

    def count(self, selected: list[str] | None = None) -> int:
        return sum(c.messages for c in self.channels.values() if selected is None or c.stream in selected)

    def messages(self, selected: list[str] | None = None) -> Iterator[RecordedMessage]:
        """Messages of the ``selected`` streams (default all of ours) in log-time order."""
        unknown = set(selected or []) - set(self.streams)
        if unknown:
            raise RecordingError(self.path, f"does not hold {', '.join(sorted(unknown))} "
                                            f"(it holds {', '.join(self.streams)})")
        topics = [c.topic for c in self.channels.values() if selected is None or c.stream in selected]
        it = self._reader.iter_messages(topics=topics, log_time_order=True)
        while True:
            try:
                _, channel, msg = next(it)
            except StopIteration:
                return
            except _DAMAGE as exc:
                raise RecordingError(self.path, f"damaged data section: {type(exc).__name__}: {exc}") from None
            rec = self.channels[channel.id]
            yield RecordedMessage(rec.stream, rec.topic, msg.log_time, msg.publish_time, msg.data)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_recording(path: str | Path) -> Recording:
    """Open and check a recording; raises :class:`RecordingError`."""
    return Recording(path)


def stereo_frames(path: str | Path, *, reorder_window: int = 32) -> Iterator[m.StereoFrame]:
    """The recorded ``camera.stereo`` frames of ``path``, decoded, in ascending frame id.

    Arrival order is put right within ``reorder_window`` frames (the camera publishes in order, so
    this only matters for a recording merged from several sources). Raises :class:`RecordingError`
    when the file is not a recording, has no ``camera.stereo`` channel, or a frame does not decode.
    Ground truth travels apart (``camera.truth``): :func:`frames_with_truth` joins it.
    """
    for frame, _ in _frames(path, reorder_window, truth=False):
        yield frame


def frames_with_truth(path: str | Path, *, reorder_window: int = 32
                      ) -> Iterator[tuple[m.StereoFrame, m.CameraTruth | None]]:
    """Like :func:`stereo_frames`, each frame with its ``camera.truth`` message joined by
    (source, frame id), or None when the recording holds no truth for it (looked for within
    ``reorder_window`` messages of the frame)."""
    yield from _frames(path, reorder_window, truth=True)


def _frames(path, reorder_window: int, truth: bool) -> Iterator[tuple[m.StereoFrame, m.CameraTruth | None]]:
    if reorder_window < 1:
        raise ValueError(f"reorder_window must be >= 1, got {reorder_window}")
    with open_recording(path) as rec:
        if "camera.stereo" not in rec.streams:
            raise RecordingError(path, f"has no camera.stereo channel (it holds {', '.join(rec.streams)})")
        truth = truth and "camera.truth" in rec.streams
        ready: list[tuple[int, int, m.StereoFrame, m.CameraTruth | None]] = []
        order = itertools.count()
        waiting: dict[tuple[str, int], m.StereoFrame] = {}  # frames whose truth has not come yet
        early: dict[tuple[str, int], m.CameraTruth] = {}  # truths whose frame has not come yet

        def done(frame: m.StereoFrame, gt: m.CameraTruth | None):
            heapq.heappush(ready, (frame.header.frame_id, next(order), frame, gt))
            while len(ready) > reorder_window:
                yield heapq.heappop(ready)[2:]

        counts = collections.Counter()
        for msg in rec.messages(["camera.stereo", "camera.truth"] if truth else ["camera.stereo"]):
            cls = m.StereoFrame if msg.stream == "camera.stereo" else m.CameraTruth
            try:
                item = decode(msg.payload, cls)
            except ProtoError as exc:
                raise RecordingError(path, f"{msg.stream} message {counts[msg.stream]} does not decode: {exc}") from None
            counts[msg.stream] += 1
            key = (item.header.source, item.header.frame_id)
            if cls is m.CameraTruth:
                if key in waiting:
                    yield from done(waiting.pop(key), item)
                else:
                    early[key] = item
                    while len(early) > reorder_window:  # truth of a frame the recording lacks
                        early.pop(next(iter(early)))
            elif not truth or key in early:
                yield from done(item, early.pop(key, None))
            else:
                waiting[key] = item
                while len(waiting) > reorder_window:  # the oldest frame's truth is not coming
                    yield from done(waiting.pop(next(iter(waiting))), None)
        for frame in waiting.values():
            yield from done(frame, None)
        while ready:
            yield heapq.heappop(ready)[2:]
