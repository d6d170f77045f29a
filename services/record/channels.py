"""What a lostcargo recording holds: its MCAP channels, their encodings and metadata.

One MCAP channel per concrete zenoh key (topic = the key), carrying each payload unchanged
(message encoding ``lostcargo-msgpack``), its schema record naming the message type and the schema
version. Beside them, Foxglove-schema channels (JSON) so the file opens in the Foxglove app: the
left image as ``foxglove.CompressedImage`` and each stixel stream as ``foxglove.ImageAnnotations``.
"""

from __future__ import annotations

import dataclasses
import json
import typing

from proto import streams
from proto.version import SCHEMA_VERSION
from services import __version__

PROFILE = "lostcargo"
MESSAGE_ENCODING = "lostcargo-msgpack"
# our schema records describe the dataclass fields as JSON; they document, the payload validates itself
SCHEMA_ENCODING = "lostcargo-fields+json"
FOXGLOVE_ENCODING = "json"
FOXGLOVE_SCHEMA_ENCODING = "jsonschema"
LIBRARY = f"lostcargo {__version__}"
FILE_METADATA = "lostcargo"

# liveliness tokens carry no payload and config travels as queries: neither can be recorded
NOT_RECORDABLE = {"alive": "liveliness tokens carry no payload", "config": "config travels as zenoh queries"}
# recorded only when asked for: status, and stereo.frame (the camera frames stereo took, again: a
# recording has them as camera.stereo, and replaying them feeds stereo, which republishes them)
OPTIONAL_STREAMS = ("status", "stereo.frame")


def recordable() -> list[str]:
    """Every stream ``--streams`` may name."""
    return [s for s in streams.STREAMS if s not in NOT_RECORDABLE]


def default_streams() -> list[str]:
    """Every data stream (status only on request)."""
    return [s for s in recordable() if s not in OPTIONAL_STREAMS]


def parse_stream_list(text: str | None, allowed: list[str], default: list[str]) -> list[str]:
    """``a,b,c`` → stream names, each checked against ``allowed``; ``None`` gives ``default``."""
    if text is None:
        return list(default)
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("--streams is empty")
    for n in names:
        if n in NOT_RECORDABLE:
            raise ValueError(f"stream {n!r} cannot be recorded: {NOT_RECORDABLE[n]}")
        if n not in allowed:
            raise ValueError(f"unknown stream {n!r}; choose from {', '.join(allowed)}")
    return list(dict.fromkeys(names))


def schema_name(stream_name: str) -> str:
    return f"lostcargo.{streams.stream(stream_name).message.MESSAGE}"


def schema_data(stream_name: str) -> bytes:
    """The schema record's body: message type, schema version and the declared fields."""
    cls = streams.stream(stream_name).message
    hints = typing.get_type_hints(cls)
    fields = {f.name: _field_text(f, hints[f.name]) for f in dataclasses.fields(cls)}
    return json.dumps({"message": cls.MESSAGE, "schema_version": SCHEMA_VERSION, "fields": fields},
                      sort_keys=True).encode()


def _field_text(f: dataclasses.Field, hint: typing.Any) -> str:
    spec = f.metadata.get("array")
    if spec:
        return f"ndarray[{'|'.join(spec['dtypes'])}; ndim {'|'.join(map(str, spec['ndim']))}]"
    return hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "").replace("proto.messages.", "")


def channel_metadata(stream_name: str, vehicle: str) -> dict[str, str]:
    s = streams.stream(stream_name)
    return {"stream": s.name, "message": s.message.MESSAGE, "schema_version": str(SCHEMA_VERSION),
            "vehicle": vehicle, "producer": s.producer}


def foxglove_topic(stream_name: str) -> str:
    """MCAP topic of the Foxglove view of a stream (not a zenoh key: these never go on the bus)."""
    if stream_name == "camera.stereo":
        return "/foxglove/camera/left"
    return "/foxglove/" + streams.stream(stream_name).path
