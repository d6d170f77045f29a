"""`lostcargo record OUT.mcap`: write bus traffic to an MCAP file until Ctrl-C, SIGTERM or --duration.

Payloads are taken off the zenoh callback into a bounded queue and written by the main thread, so
compression and JPEG encoding never run on zenoh's threads. A full queue holds the callback back
(the bus then slows down rather than the recording losing messages).
"""

from __future__ import annotations

import argparse
import queue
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
from services.record.writer import COMPRESSIONS, Recorder, part_path

_POLL_S = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="OUT.mcap", help="file to write (appears once the recording is finished)")
    parser.add_argument("--streams", default=None, metavar="A,B,...",
                        help=f"streams to record (default {','.join(ch.default_streams())}; "
                             f"also: {','.join(ch.OPTIONAL_STREAMS)})")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    parser.add_argument("--no-foxglove", action="store_true", help="leave out the Foxglove image/annotation channels")
    parser.add_argument("--image-format", choices=IMAGE_FORMATS, default="jpeg", help="Foxglove image (default jpeg)")
    parser.add_argument("--compression", choices=sorted(COMPRESSIONS), default="zstd", help="MCAP chunk compression")
    parser.add_argument("--queue", type=int, default=64, metavar="N", help="messages buffered before the bus is held back")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_bus_arguments(parser)


class Intake:
    """The subscriber side: zenoh callbacks put ``(stream, key, payload, receive ns)`` on a queue."""

    def __init__(self, depth: int):
        self.queue: queue.Queue = queue.Queue(maxsize=depth)
        self.closing = threading.Event()
        self.lost_at_stop = 0

    def callback(self, name: str):
        def on_sample(sample) -> None:
            item = (name, str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())
            while not self.closing.is_set():
                try:
                    self.queue.put(item, timeout=_POLL_S)
                    return
                except queue.Full:
                    continue
            self.lost_at_stop += 1  # arrived while the recording was closing

        return on_sample


def check_args(args: argparse.Namespace) -> tuple[Path, list[str]]:
    """Output path and streams, or ValueError naming the bad flag."""
    out = Path(args.out)
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 seconds, got {args.duration}")
    if args.queue < 1:
        raise ValueError(f"--queue must be >= 1, got {args.queue}")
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
        try:
            item = intake.queue.get(timeout=_POLL_S)
        except queue.Empty:
            continue
        rec.add(*item)
        bar.update(1)
        bar.set_postfix_str(f"{rec.bytes / 1e6:.1f} MB", refresh=False)


def drain(rec: Recorder, intake: Intake) -> None:
    while True:
        try:
            rec.add(*intake.queue.get_nowait())
        except queue.Empty:
            return


def record(rec: Recorder, session, vehicle: str, names: list[str], args: argparse.Namespace) -> None:
    intake = Intake(args.queue)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    subs = [session.declare_subscriber(streams.pattern(vehicle, n), intake.callback(n)) for n in names]
    print(f"lostcargo record: recording {len(names)} streams into {rec.path}", file=sys.stderr, flush=True)
    deadline = time.monotonic() + args.duration if args.duration else None
    try:
        with tqdm(desc=f"record {rec.path.name}", unit="msg", disable=args.no_progress, file=sys.stderr) as bar:
            pump(rec, intake, stop, deadline, bar)
    finally:
        intake.closing.set()
        for s in subs:
            s.undeclare()
        for s, handler in previous.items():
            signal.signal(s, handler)
    drain(rec, intake)
    if intake.lost_at_stop:
        print(f"lostcargo record: {intake.lost_at_stop} messages arrived while stopping and were not written",
              file=sys.stderr)


def report(rec: Recorder, started: float) -> str:
    counts = ", ".join(f"{n} {c}" for n, c in sorted(rec.messages.items())) or "no messages"
    extra = f"; no Foxglove view of {dict(rec.unviewable)} (payloads did not decode)" if rec.unviewable else ""
    return (f"lostcargo record: wrote {rec.path} ({sum(rec.messages.values())} messages: {counts}; "
            f"{rec.bytes / 1e6:.1f} MB before compression; {time.monotonic() - started:.1f} s){extra}")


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
        record(rec, session, opts.vehicle, names, args)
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
    print(report(rec, started), flush=True)
    return 0
