"""`lostcargo foxglove`: serve the live bus to the Foxglove app over its WebSocket protocol.

The same Foxglove views a recording carries (left image, stixels as image annotations), made live:
the newest payload of each stream is converted on a worker thread, and only while a client
watches that channel, so an idle viewer costs the bus nothing and a slow one never holds it back.
"""

from __future__ import annotations

import argparse
import collections
import logging
import signal
import sys
import threading
import time

from proto import ProtoError
from proto import streams
from services.common.bus import add_bus_arguments, open_session, options_from_args
from services.record import channels as ch
from services.record import foxglove as fx

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765  # the Foxglove app's default for a WebSocket connection


def viewable() -> list[str]:
    """Streams with a Foxglove view."""
    return [s for s in ch.recordable() if fx.schema_of(s)]


def default_views() -> list[str]:
    """What is shown unless ``--streams`` names more (stereo's copy of the camera frames only on request)."""
    return [s for s in viewable() if s not in ch.OPTIONAL_STREAMS]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT}; 0 = any free one)")
    parser.add_argument("--streams", default=None, metavar="A,B,...",
                        help=f"streams to show (default {','.join(default_views())}; also: "
                             f"{','.join(s for s in viewable() if s not in default_views())})")
    parser.add_argument("--image-format", choices=fx.IMAGE_FORMATS, default="jpeg", help="image encoding (default jpeg)")
    add_bus_arguments(parser)


class LiveView:
    """Newest payload per stream → its Foxglove view on ``channels[stream]`` (``foxglove.Channel``)."""

    def __init__(self, channels: dict, image_format: str):
        self.channels = channels
        self.image_format = image_format
        self._latest: dict[str, tuple[bytes, int]] = {}
        self._cond = threading.Condition()
        self.skipped: collections.Counter[str] = collections.Counter()
        self.bad: collections.Counter[str] = collections.Counter()
        self.sent: collections.Counter[str] = collections.Counter()

    def callback(self, name: str):
        channel = self.channels[name]

        def on_sample(sample) -> None:
            if not channel.has_sinks():
                return  # nobody watches: not even the copy out of zenoh
            with self._cond:
                if name in self._latest:
                    self.skipped[name] += 1
                self._latest[name] = (sample.payload.to_bytes(), time.time_ns())
                self._cond.notify()

        return on_sample

    def step(self, timeout: float) -> bool:
        """Convert and send one pending payload; False when none came within ``timeout``."""
        with self._cond:
            if not self._latest:
                self._cond.wait(timeout)
            if not self._latest:
                return False
            name = next(iter(self._latest))
            payload, received = self._latest.pop(name)
        try:
            body = fx.view(name, payload, self.image_format)
        except ProtoError as exc:
            self.bad[name] += 1
            log.warning("%s: payload not shown: %s", name, exc)
            return True
        self.channels[name].log(fx.to_json(body), log_time=received)
        self.sent[name] += 1
        return True

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self.step(0.1)


def make_channels(foxglove, context, names: list[str]) -> dict:
    out = {}
    for n in names:
        schema = fx.schema_of(n)
        out[n] = foxglove.Channel(ch.foxglove_topic(n), message_encoding=ch.FOXGLOVE_ENCODING, context=context,
                                  schema=foxglove.Schema(name=schema, encoding=ch.FOXGLOVE_SCHEMA_ENCODING,
                                                         data=fx.to_json(fx.SCHEMAS[schema])),
                                  metadata=ch.channel_metadata(n, "") | {"view_of": ch.MESSAGE_ENCODING})
    return out


def run(args: argparse.Namespace) -> int:
    try:
        import foxglove
    except ImportError as exc:
        print(f"lostcargo foxglove: the foxglove-sdk package is missing ({exc}); pip install foxglove-sdk",
              file=sys.stderr)
        return 2
    try:
        names = ch.parse_stream_list(args.streams, viewable(), default_views())
        opts = options_from_args(args)
    except ValueError as exc:
        print(f"lostcargo foxglove: {exc}", file=sys.stderr)
        return 2
    context = foxglove.Context()
    try:
        server = foxglove.start_server(name="lostcargo", host=args.host, port=args.port, context=context)
    except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types for a busy port
        print(f"lostcargo foxglove: cannot serve on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return 2
    view = LiveView(make_channels(foxglove, context, names), args.image_format)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    session = open_session(opts)
    try:
        subs = [session.declare_subscriber(streams.pattern(opts.vehicle, n), view.callback(n)) for n in names]
        print(f"lostcargo foxglove: ws://{args.host}:{server.port} serving {', '.join(names)} "
              "(Foxglove app: Open connection → Foxglove WebSocket)", flush=True)
        view.run(stop)
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        server.stop()
    print(f"lostcargo foxglove: sent {dict(view.sent)}, skipped for newer {dict(view.skipped)}", flush=True)
    return 0
