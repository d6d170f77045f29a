"""Writing a recording: payloads as they came off the bus, plus their Foxglove views.

:class:`Recorder` writes to ``OUT.mcap.part`` and renames it to ``OUT.mcap`` only once the MCAP
summary is written, so a file under the final name is always complete.
"""

from __future__ import annotations

import collections
import logging
import os
from pathlib import Path

from mcap.writer import CompressionType, Writer

from proto import ProtoError
from proto.codec import decode_obj
from proto.version import SCHEMA_VERSION
from services.record import channels as ch
from services.record import foxglove as fx

log = logging.getLogger(__name__)

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
# lz4: about twice as fast as zstd on camera frames (files about 1.4x larger), and a live recorder
# has to keep up with the camera
DEFAULT_COMPRESSION = "lz4"


def part_path(path: Path) -> Path:
    return path.with_name(path.name + ".part")


def capture_stamp(payload: bytes) -> int | None:
    """``header.stamp_ns`` of a payload, ``None`` when it has none (cheap: arrays stay views)."""
    try:
        stamp = decode_obj(payload).get("header", {}).get("stamp_ns")
    except (ProtoError, AttributeError):
        return None
    return stamp if isinstance(stamp, int) and not isinstance(stamp, bool) and stamp > 0 else None


class Recorder:
    """One MCAP recording. ``add`` each payload, then ``finish`` (or use it as a context manager)."""

    def __init__(self, path: str | Path, vehicle: str, *, foxglove: bool = True, image_format: str = "jpeg",
                 compression: str = DEFAULT_COMPRESSION):
        if image_format not in fx.IMAGE_FORMATS:
            raise ValueError(f"image format {image_format!r}: choose from {', '.join(fx.IMAGE_FORMATS)}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r}: choose from {', '.join(COMPRESSIONS)}")
        self.path = Path(path)
        self.vehicle = vehicle
        self.foxglove = foxglove
        self.image_format = image_format
        self._part = part_path(self.path)
        self._file = open(self._part, "wb")
        self._writer = Writer(self._file, compression=COMPRESSIONS[compression])
        self._writer.start(profile=ch.PROFILE, library=ch.LIBRARY)
        self._writer.add_metadata(ch.FILE_METADATA, {"vehicle": vehicle, "schema_version": str(SCHEMA_VERSION),
                                                      "recorder": ch.LIBRARY})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: collections.Counter[int] = collections.Counter()
        self.messages: collections.Counter[str] = collections.Counter()
        self.views: collections.Counter[str] = collections.Counter()
        self.unviewable: collections.Counter[str] = collections.Counter()
        self.bytes = 0
        self.finished = False

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return self._schemas[name]

    def _channel(self, topic: str, encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding=encoding,
                                                                  schema_id=schema_id, metadata=metadata)
        return self._channels[topic]

    def _put(self, channel_id: int, log_time_ns: int, publish_time_ns: int, data: bytes) -> None:
        self._writer.add_message(channel_id=channel_id, log_time=log_time_ns, publish_time=publish_time_ns,
                                 data=data, sequence=self._sequence[channel_id])
        self._sequence[channel_id] += 1
        self.bytes += len(data)

    def add(self, stream_name: str, key: str, payload: bytes, log_time_ns: int) -> None:
        """Record ``payload`` as received on ``key`` at ``log_time_ns`` (and its Foxglove view)."""
        if self.finished:
            raise RuntimeError(f"{self.path}: recording already finished")
        schema_id = self._schema(ch.schema_name(stream_name), ch.SCHEMA_ENCODING, ch.schema_data(stream_name))
        cid = self._channel(key, ch.MESSAGE_ENCODING, schema_id, ch.channel_metadata(stream_name, self.vehicle))
        # publish time is the capture stamp: that is what Foxglove pairs images and annotations by
        published = capture_stamp(payload) or log_time_ns
        self._put(cid, log_time_ns, published, payload)
        self.messages[stream_name] += 1
        if self.foxglove and fx.schema_of(stream_name):
            self._add_view(stream_name, payload, log_time_ns, published)

    def _add_view(self, stream_name: str, payload: bytes, log_time_ns: int, published: int) -> None:
        try:
            body = fx.view(stream_name, payload, self.image_format)
        except ProtoError as exc:
            # the raw payload is recorded anyway; only its picture is missing
            self.unviewable[stream_name] += 1
            log.debug("no Foxglove view of a %s payload: %s", stream_name, exc)
            return
        schema = fx.schema_of(stream_name)
        sid = self._schema(schema, ch.FOXGLOVE_SCHEMA_ENCODING, fx.to_json(fx.SCHEMAS[schema]))
        cid = self._channel(ch.foxglove_topic(stream_name), ch.FOXGLOVE_ENCODING, sid,
                            {"stream": stream_name, "view_of": ch.MESSAGE_ENCODING})
        self._put(cid, log_time_ns, published, fx.to_json(body))
        self.views[stream_name] += 1

    def finish(self) -> Path:
        """Write the summary, flush to disk and move the file to its final name."""
        if self.finished:
            return self.path
        self.finished = True
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        os.replace(self._part, self.path)
        return self.path

    def abort(self) -> None:
        """Give up: nothing is left under either name."""
        self.finished = True
        self._file.close()
        self._part.unlink(missing_ok=True)

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # an interrupted recording is still a good recording of what came so far
        try:
            self.finish()
        except Exception:
            self.abort()
            raise
