"""The one table of streams: key expression, message type and expected rate.

Keys are ``lostcargo/<vehicle>/<path>``; ``{name}`` parts of a path are filled by :func:`key` and
become ``*`` in :func:`pattern`. Nothing else in the code base spells a key.
Health follows the expected rate: a stream is *alive* when its last message came within
``ALIVE_PERIODS`` periods and its rate is *ok* within ``RATE_OK`` of the expected one.
"""

from __future__ import annotations

import re
import string
from dataclasses import dataclass

from proto import messages as m

ROOT = "lostcargo"
DEFAULT_VEHICLE = "ego"
# Where one node's processes meet unless told otherwise: the hub router and the gateway, on loopback.
HUB_HOST, HUB_PORT = "127.0.0.1", 7447
HUB_ENDPOINT = f"tcp/{HUB_HOST}:{HUB_PORT}"
GATEWAY_HOST, GATEWAY_PORT = "127.0.0.1", 8080
GATEWAY_HTTP = f"{GATEWAY_HOST}:{GATEWAY_PORT}"
ALIVE_PERIODS = 10.0
RATE_OK = (0.8, 1.2)
CAMERA_RATE_HZ = 10.0


@dataclass(frozen=True)
class Stream:
    name: str
    path: str  # relative to lostcargo/<vehicle>, may hold {placeholders}
    message: type | None  # None: not a data stream (liveliness tokens, queryables)
    rate_hz: float | None  # expected rate; None for events
    producer: str  # the service that publishes it

    @property
    def parts(self) -> list[str]:
        return [f for _, f, _, _ in string.Formatter().parse(self.path) if f]


_TABLE = [
    Stream("camera.stereo", "camera/stereo", m.StereoFrame, CAMERA_RATE_HZ, "camera"),
    # every camera frame announced without pixels (for subscribers that only count frames)
    Stream("camera.frame", "camera/frame", m.FrameInfo, CAMERA_RATE_HZ, "camera"),
    # ground truth of each frame, only while the camera's ground_truth option is on and the source has it
    Stream("camera.truth", "camera/truth", m.CameraTruth, None, "camera"),
    # the camera frames stereo matches, each published as its matching starts: UON and FPHT work on
    # exactly these (stereo paces the pipeline, services/stereo/node.py)
    Stream("stereo.frame", "stereo/frame", m.StereoFrame, CAMERA_RATE_HZ, "stereo"),
    Stream("stereo.disparity", "stereo/disparity", m.Disparity, CAMERA_RATE_HZ, "stereo"),
    Stream("uon.heatmap", "uon/heatmap", m.HeatMap, CAMERA_RATE_HZ, "uon"),
    Stream("uon.stixels", "uon/stixels", m.StixelFrame, CAMERA_RATE_HZ, "uon"),
    Stream("fpht.stixels", "fpht/stixels", m.StixelFrame, CAMERA_RATE_HZ, "fpht"),
    Stream("fusion.stixels", "fusion/stixels", m.StixelFrame, CAMERA_RATE_HZ, "fusion"),
    # fused stixels above p_thresh but off the driving corridor, only while FusionConfig enables one
    Stream("fusion.off_corridor", "fusion/off_corridor", m.StixelFrame, None, "fusion"),
    Stream("dropped", "dropped/{stage}", m.FrameDropped, None, "*"),
    Stream("status", "status/{service}/{instance}", m.Status, 1.0, "*"),
    Stream("config", "config/{service}", m.ConfigUpdate, None, "gateway"),
    Stream("alive", "alive/{service}/{instance}", None, None, "*"),
]
STREAMS: dict[str, Stream] = {s.name: s for s in _TABLE}


def stream(name: str) -> Stream:
    try:
        return STREAMS[name]
    except KeyError:
        raise KeyError(f"unknown stream {name!r}; known: {sorted(STREAMS)}") from None


_SAFE = re.compile(r"^[A-Za-z0-9_.\-]+$")


def key(vehicle: str, name: str, **parts: str) -> str:
    """The concrete key of stream ``name`` for ``vehicle`` (every placeholder given)."""
    s = stream(name)
    missing = set(s.parts) - set(parts)
    if missing:
        raise KeyError(f"stream {name!r} needs {sorted(missing)}")
    for value in (vehicle, *parts.values()):
        if not _SAFE.match(str(value)):
            raise ValueError(f"key part {value!r} may only hold letters, digits, '_', '-', '.'")
    return f"{ROOT}/{vehicle}/{s.path.format(**parts)}"


def pattern(vehicle: str, name: str, **parts: str) -> str:
    """A key expression matching stream ``name``; placeholders not given become ``*``."""
    s = stream(name)
    fill = {p: parts.get(p, "*") for p in s.parts}
    return f"{ROOT}/{vehicle}/{s.path.format(**fill)}"


def parse(vehicle: str, name: str, concrete: str) -> dict[str, str]:
    """Placeholders of a concrete key of stream ``name`` (``{}`` when it has none)."""
    s = stream(name)
    regex = re.escape(f"{ROOT}/{vehicle}/") + re.sub(r"\\\{(\w+)\\\}", r"(?P<\1>[^/]+)", re.escape(s.path))
    match = re.fullmatch(regex, concrete)
    if not match:
        raise ValueError(f"{concrete!r} is not a key of stream {name!r}")
    return match.groupdict()


def health(name: str, last_age_s: float | None, rate_hz: float | None) -> dict[str, bool]:
    """Alive / rate-ok of a stream from the age of its last message and its measured rate."""
    s = stream(name)
    if s.rate_hz is None:
        return {"alive": last_age_s is not None, "rate_ok": True}
    alive = last_age_s is not None and last_age_s <= ALIVE_PERIODS / s.rate_hz
    lo, hi = RATE_OK
    rate_ok = alive and rate_hz is not None and lo * s.rate_hz <= rate_hz <= hi * s.rate_hz
    return {"alive": alive, "rate_ok": rate_ok}
