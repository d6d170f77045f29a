"""`lostcargo record OUT.mcap`: write bus traffic to an MCAP file until Ctrl-C, SIGTERM or --duration.

Zenoh callbacks only put payloads on a queue bounded in bytes; the main thread compresses and
writes, so that work never runs on zenoh's threads. A recorder must never hold the vehicle's bus
back: when the writer falls behind by more than ``--buffer-mb`` a message is dropped, counted per
stream and reported, and the file stays a valid recording of the rest.
"""

from __future__ import annotations

import argparse
import collections
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

from proto import streams
from services.common.bus import add_bus_arguments, open_session, options_from_args
from services.record import channels as ch
from services.record.foxglove import IMAGE_FORMATS
from services.record.writer import COMPRESSIONS, DEFAULT_COMPRESSION, Recorder, part_path

log = logging.getLogger(__name__)

_POLL_S = 0.1
_WARN_EVERY_S = 5.0
Item = tuple[str, str, bytes, int]  # stream, key, payload, receive time (ns since the epoch)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="OUT.mcap", help="file to write (appears once the recording is finished)")
    parser.add_argument("--streams", default=None, metavar="A,B,...",
                        help=f"streams to record (default {','.join(ch.default_streams())}; "
                             f"also: {','.join(ch.OPTIONAL_STREAMS)})")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    parser.add_argument("--no-foxglove", action="store_true", help="leave out the Foxglove image/annotation channels")
    parser.add_argument("--image-format", choices=IMAGE_FORMATS, default="jpeg", help="Foxglove image (default jpeg)")
    parser.add_argument("--compression", choices=sorted(COMPRESSIONS), default=DEFAULT_COMPRESSION,
                        help=f"MCAP chunk compression (default {DEFAULT_COMPRESSION}; zstd: smaller files, slower)")
    parser.add_argument("--buffer-mb", type=float, default=512.0, metavar="MB",
                        help="payloads held while the writer is behind before messages are dropped (default 512)")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_bus_arguments(parser)


class Intake:
    """Zenoh callbacks → a queue of :data:`Item` bounded in bytes; never blocks a callback."""

    def __init__(self, max_bytes: int):
        self.max_bytes = max_bytes
        self._items: collections.deque[Item] = collections.deque()
        self._bytes = 0
        self._cond = threading.Condition()
        self._closed = False
        self._warned = -1e9
        self.dropped: collections.Counter[str] = collections.Counter()
        self.lost_at_stop = 0

    def offer(self, name: str, key: str, payload: bytes, received_ns: int) -> bool:
        """Queue one message; False when it was dropped (buffer full, or the recording closing)."""
        with self._cond:
            if self._closed:
                self.lost_at_stop += 1
                return False
            if self._items and self._bytes + len(payload) > self.max_bytes:
                self.dropped[name] += 1
                self._warn_dropped()
                return False
            self._items.append((name, key, payload, received_ns))
            self._bytes += len(payload)
            self._cond.notify()
            return True

    def _warn_dropped(self) -> None:
        now = time.monotonic()
        if now - self._warned >= _WARN_EVERY_S:
            self._warned = now
            log.warning("writer behind by %.0f MB: dropped so far %s", self._bytes / 1e6, dict(self.dropped))

    def callback(self, name: str):
        def on_sample(sample) -> None:
            self.offer(name, str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

        return on_sample

    def get(self, timeout: float) -> Item | None:
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            if not self._items:
                return None
            item = self._items.popleft()
            self._bytes -= len(item[2])
            return item

    def close(self) -> list[Item]:
        """Refuse what comes from now on; the messages still queued."""
        with self._cond:
            self._closed = True
            rest, self._items, self._bytes = list(self._items), collections.deque(), 0
            return rest


def check_args(args: argparse.Namespace) -> tuple[Path, list[str]]:
    """Output path and streams, or ValueError naming the bad flag."""
    out = Path(args.out)
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 seconds, got {args.duration}")
    if not args.buffer_mb > 0:
        raise ValueError(f"--buffer-mb must be > 0, got {args.buffer_mb}")
    if not out.parent.is_dir():
        raise ValueError(f"{out}: folder {out.parent} does not exist")
    if out.is_dir():
        raise ValueError(f"{out} is a folder")
    if out.exists() and not args.force:
        raise ValueError(f"{out} exists; pass --force to overwrite it")
    return out, ch.parse_stream_list(args.streams, ch.recordable(), ch.default_streams())


def pump(rec: Recorder, intake: Intake, stop: threading.Event, deadline: float | None, bar) -> None:
    """Write what arrives until ``stop`` is set or ``deadline`` (monotonic) passes."""
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        item = intake.get(_POLL_S)
        if item is None:
            continue
        rec.add(*item)
        bar.update(1)
        dropped = sum(intake.dropped.values())
        bar.set_postfix_str(f"{rec.bytes / 1e6:.1f} MB" + (f", {dropped} dropped" if dropped else ""), refresh=False)


def record(rec: Recorder, session, vehicle: str, names: list[str], args: argparse.Namespace) -> Intake:
    intake = Intake(int(args.buffer_mb * 1e6))
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    subs = [session.declare_subscriber(streams.pattern(vehicle, n), intake.callback(n)) for n in names]
    print(f"lostcargo record: recording {len(names)} streams into {rec.path}", file=sys.stderr, flush=True)
    deadline = time.monotonic() + args.duration if args.duration else None
    try:
        with tqdm(desc=f"record {rec.path.name}", unit="msg", disable=args.no_progress, file=sys.stderr) as bar:
            pump(rec, intake, stop, deadline, bar)
    finally:
        rest = intake.close()
        for s in subs:
            s.undeclare()
        for s, handler in previous.items():
            signal.signal(s, handler)
    for item in rest:
        rec.add(*item)
    return intake


def report(rec: Recorder, intake: Intake, started: float) -> str:
    counts = ", ".join(f"{n} {c}" for n, c in sorted(rec.messages.items())) or "no messages"
    line = (f"lostcargo record: wrote {rec.path} ({sum(rec.messages.values())} messages: {counts}; "
            f"{rec.bytes / 1e6:.1f} MB before compression; {time.monotonic() - started:.1f} s)")
    if intake.dropped:
        line += f"; dropped while the writer was behind: {dict(intake.dropped)}"
    if intake.lost_at_stop:
        line += f"; {intake.lost_at_stop} arrived while stopping"
    if rec.unviewable:
        line += f"; no Foxglove view of {dict(rec.unviewable)} (payloads did not decode)"
    return line


def run(args: argparse.Namespace) -> int:
    try:
        out, names = check_args(args)
        opts = options_from_args(args)
        rec = Recorder(out, opts.vehicle, foxglove=not args.no_foxglove, image_format=args.image_format,
                       compression=args.compression)
    except (ValueError, OSError) as exc:
        print(f"lostcargo record: {exc}", file=sys.stderr)
        return 2
    started = time.monotonic()
    session = None
    try:
        session = open_session(opts)
        intake = record(rec, session, opts.vehicle, names, args)
        rec.finish()
    except KeyboardInterrupt:  # before the signal handlers were in place
        rec.abort()
        return 130
    except Exception as exc:  # noqa: BLE001 - whatever failed, leave no half-written file behind
        rec.abort()
        print(f"lostcargo record: {out}: {type(exc).__name__}: {exc} (nothing written; "
              f"{part_path(out).name} removed)", file=sys.stderr)
        return 1
    finally:
        if session is not None:
            session.close()
    print(report(rec, intake, started), flush=True)
    return 0
