"""A bus observer run inside a lab node: prints liveliness events and received records as JSON lines.

``python -m tests.deploy.watch_bus --mode client --connect E [--stream dropped] [--query-config SERVICE]``
Every line is ``{"t": monotonic_s, "event": ..., ...}`` and flushed, so a test can follow it live.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

from proto import ProtoError
from proto import streams
from proto.schema import decode
from services.common.bus import add_bus_arguments, open_session, options_from_args

_lock = threading.Lock()


def emit(event: str, **fields) -> None:
    with _lock:
        sys.stdout.write(json.dumps({"t": time.monotonic(), "event": event, **fields}) + "\n")
        sys.stdout.flush()


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--stream", action="append", default=[], help="data stream to report, repeatable")
    add_bus_arguments(parser)
    args = parser.parse_args()
    opts = options_from_args(args)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    session = open_session(opts)
    entities = []
    try:
        def on_alive(sample) -> None:
            parts = streams.parse(opts.vehicle, "alive", str(sample.key_expr))
            emit("alive", kind="put" if str(sample.kind) == str(sample.kind.PUT) else "delete", **parts)

        entities.append(session.liveliness().declare_subscriber(streams.pattern(opts.vehicle, "alive"), on_alive,
                                                                history=True))
        for name in args.stream:
            cls = streams.stream(name).message

            def on_data(sample, _name=name, _cls=cls) -> None:
                try:
                    msg = decode(sample.payload.to_bytes(), _cls)
                except ProtoError as exc:
                    emit("bad", stream=_name, kind=exc.kind)
                    return
                header = getattr(msg, "header", None)
                emit("data", stream=_name, key=str(sample.key_expr),
                     frame_id=getattr(header, "frame_id", None), source=getattr(header, "source", None))

            entities.append(session.declare_subscriber(streams.pattern(opts.vehicle, name), on_data))
        emit("ready")
        while not stop.wait(0.2):
            pass
    finally:
        for e in entities:
            e.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
