"""`lostcargo replay IN.mcap`: publish a recording back on the bus, payloads and frame ids unchanged.

Messages go out in recorded log-time order, paced by the recorded log times divided by ``--rate``
(0: as fast as the bus takes them). Keys are rebuilt for the target vehicle (``--vehicle``,
default ego), so a recording of one vehicle can feed another system.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import zenoh
from tqdm import tqdm

from proto import streams
from services.common.bus import add_bus_arguments, open_session, options_from_args
from services.record import channels as ch
from services.record.reader import Recording, RecordingError, open_recording

# replaying recorded status would make the gateway show services that are not running
NOT_REPLAYED_BY_DEFAULT = ("status",)
_FLUSH_S = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN.mcap", help="a file written by lostcargo record")
    parser.add_argument("--rate", type=float, default=1.0, metavar="X",
                        help="speed: 1 as recorded (default), 2 twice as fast, 0 as fast as possible")
    parser.add_argument("--streams", default=None, metavar="A,B,...",
                        help="streams to publish (default every recorded stream but status), "
                             "e.g. camera.stereo,camera.frame to feed a running `lostcargo up --no-camera`")
    parser.add_argument("--wait", type=float, default=10.0, metavar="S",
                        help="seconds to wait for a subscriber before publishing (default 10)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_bus_arguments(parser)


def due_s(log_time_ns: int, first_ns: int, rate: float) -> float:
    """Seconds after the start at which a message recorded at ``log_time_ns`` goes out.

    Example:
        >>> due_s(3_000_000_000, 1_000_000_000, 2.0), due_s(3_000_000_000, 1_000_000_000, 0.0)
        (1.0, 0.0)
    """
    if rate < 0:
        raise ValueError(f"--rate must be >= 0, got {rate}")
    return 0.0 if rate == 0 else max(0, log_time_ns - first_ns) / 1e9 / rate


def selected_streams(rec: Recording, text: str | None) -> list[str]:
    default = [s for s in rec.streams if s not in NOT_REPLAYED_BY_DEFAULT] or rec.streams
    names = ch.parse_stream_list(text, ch.recordable(), default)
    missing = [n for n in names if n not in rec.streams]
    if missing:
        raise RecordingError(rec.path, f"holds no {', '.join(missing)} (it holds {', '.join(rec.streams)})")
    return names


def publishers(session, rec: Recording, names: list[str], vehicle: str) -> dict[str, zenoh.Publisher]:
    """recorded key → publisher on the same stream and placeholders for ``vehicle``."""
    out = {}
    for c in rec.channels.values():
        if c.stream in names:
            parts = streams.parse(c.vehicle, c.stream, c.topic)
            out[c.topic] = session.declare_publisher(streams.key(vehicle, c.stream, **parts),
                                                     congestion_control=zenoh.CongestionControl.BLOCK)
    return out


def wait_for_subscriber(pubs: dict[str, zenoh.Publisher], wait_s: float, stop: threading.Event) -> bool:
    deadline = time.monotonic() + wait_s
    while not stop.is_set():
        if any(p.matching_status.matching for p in pubs.values()):
            return True
        if time.monotonic() >= deadline:
            return False
        stop.wait(0.05)
    return False


def play(rec: Recording, names: list[str], pubs, rate: float, stop: threading.Event, bar) -> int:
    """Publish every selected message on time; returns how many went out."""
    sent = 0
    start = time.monotonic()
    for msg in rec.messages(names):
        delay = start + due_s(msg.log_time_ns, rec.start_ns, rate) - time.monotonic()
        if (delay > 0 and stop.wait(delay)) or stop.is_set():
            break
        pubs[msg.key].put(msg.payload)
        sent += 1
        bar.update(1)
    return sent


def run(args: argparse.Namespace) -> int:
    try:
        opts = options_from_args(args)
        due_s(0, 0, args.rate)
        rec = open_recording(args.input)
    except (ValueError, OSError) as exc:  # RecordingError is a ValueError
        print(f"lostcargo replay: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    try:
        names = selected_streams(rec, args.streams)
        session = open_session(opts)
        pubs = publishers(session, rec, names, opts.vehicle)
        if not wait_for_subscriber(pubs, args.wait, stop) and not stop.is_set():
            print(f"lostcargo replay: nobody subscribes to {', '.join(names)} after {args.wait:g} s; "
                  "publishing anyway", file=sys.stderr)
        total = rec.count(names)
        with tqdm(total=total, desc=f"replay {rec.path.name}", unit="msg", disable=args.no_progress,
                  file=sys.stderr) as bar:
            sent = play(rec, names, pubs, args.rate, stop, bar)
        time.sleep(_FLUSH_S)  # let the last puts leave before the session closes
    except (ValueError, RecordingError) as exc:
        print(f"lostcargo replay: {exc}", file=sys.stderr)
        return 2
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if session is not None:
            session.close()
        rec.close()
    note = " (stopped early)" if sent < total else ""
    print(f"lostcargo replay: published {sent} of {total} messages of {', '.join(names)} from {rec.path}{note}",
          flush=True)
    return 0
