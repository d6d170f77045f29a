"""`lostcargo status`: listen on the bus for a while and print what each service reports."""

from __future__ import annotations

import argparse
import json
import threading
import time

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.schema import decode, to_obj
from services.common.bus import add_bus_arguments, open_session, options_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--wait", type=float, default=2.5, help="seconds to listen (default 2.5)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_bus_arguments(parser)


def collect(session, vehicle: str, wait_s: float) -> dict[str, dict]:
    """Latest status per ``service/instance`` plus liveliness, gathered for ``wait_s`` seconds."""
    seen: dict[str, dict] = {}
    lock = threading.Lock()

    def on_status(sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), m.Status)
        except ProtoError:
            return
        with lock:
            entry = seen.setdefault(f"{st.service}/{st.instance}", {})
            entry.update(to_obj(st))

    def on_alive(sample) -> None:
        parts = streams.parse(vehicle, "alive", str(sample.key_expr))
        with lock:
            entry = seen.setdefault(f"{parts['service']}/{parts['instance']}", {})
            entry["alive"] = str(sample.kind) == str(sample.kind.PUT)

    subs = [
        session.declare_subscriber(streams.pattern(vehicle, "status"), on_status),
        session.liveliness().declare_subscriber(streams.pattern(vehicle, "alive"), on_alive, history=True),
    ]
    time.sleep(wait_s)
    for s in subs:
        s.undeclare()
    return seen


def run(args: argparse.Namespace) -> int:
    opts = options_from_args(args)
    session = open_session(opts)
    try:
        seen = collect(session, opts.vehicle, args.wait)
    finally:
        session.close()
    if args.json:
        print(json.dumps(seen, indent=2, sort_keys=True))
        return 0 if seen else 1
    if not seen:
        print("no service seen on the bus")
        return 1
    print(f"{'service/instance':40} {'alive':5} {'state':9} {'in':>7} {'out':>7} {'drop':>6} {'p50ms':>7} {'fps':>6} errors")
    for name, st in sorted(seen.items()):
        print(f"{name:40} {str(st.get('alive', '?')):5} {st.get('state', '?'):9} {st.get('frames_in', 0):7} "
              f"{st.get('frames_out', 0):7} {st.get('frames_dropped', 0):6} {st.get('latency_p50_ms', 0):7.1f} "
              f"{st.get('fps', 0):6.1f} {st.get('errors', {})}")
    return 0
