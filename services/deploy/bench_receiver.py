"""The receiving end of the network bench, run inside one lab node (``ip netns exec``).

Prints the figures of :func:`services.bench.bus.hop_figures` as one JSON line; the sender runs in
the other node and dials *its* router at the same loopback endpoint.
"""

from __future__ import annotations

import argparse
import json

from proto.streams import HUB_ENDPOINT

from services.bench.bus import hop_figures


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", default=HUB_ENDPOINT)
    parser.add_argument("--sender-netns", required=True)
    parser.add_argument("--frames-paced", type=int, default=60)
    parser.add_argument("--frames-flood", type=int, default=100)
    args = parser.parse_args()
    figures = hop_figures(args.connect, frames_paced=args.frames_paced, frames_flood=args.frames_flood,
                          sender_prefix=["ip", "netns", "exec", args.sender_netns])
    print(json.dumps(figures), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
