"""Polls the gateway's /status from inside a lab node and prints one JSON line per answer.

``python -m tests.deploy.poll_status URL [--every S]``: ``{"t", "event": "status", "up": {service: bool},
"fused_frames": N}``, or ``{"event": "error", "error": ...}`` while the gateway does not answer.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
import urllib.request


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("url")
    parser.add_argument("--every", type=float, default=0.5)
    args = parser.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    while not stop.is_set():
        try:
            with urllib.request.urlopen(args.url, timeout=2) as resp:
                doc = json.load(resp)
            line = {"t": time.monotonic(), "event": "status",
                    "up": {name: s.get("up", False) for name, s in doc.get("services", {}).items()},
                    "fused_frames": doc.get("pipeline", {}).get("fused_frames", 0)}
        except Exception as exc:  # noqa: BLE001 - the gateway may not be up yet; say so and go on
            line = {"t": time.monotonic(), "event": "error", "error": str(exc)}
        sys.stdout.write(json.dumps(line) + "\n")
        sys.stdout.flush()
        stop.wait(args.every)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
