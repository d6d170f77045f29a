"""A test process for the multi-host tests: publishes small camera frames under its own source name,
holds a liveliness token and can send one config update, printing the replies as a JSON line.

``python -m tests.deploy.probe --source NAME [--frames N] [--query-config SERVICE] [--hold S] BUS FLAGS``
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import zenoh

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.schema import decode, encode
from services.common.bus import add_bus_arguments, open_session, options_from_args


def frame(source: str, fid: int) -> m.StereoFrame:
    img = np.full((8, 16, 3), fid % 256, np.uint8)
    cam = m.CameraModel(fx=10.0, fy=10.0, u0=8.0, v0=4.0, baseline_m=0.2, height_m=1.2, pitch_rad=0.0,
                        width=16, height=8)
    return m.StereoFrame(header=m.Header(source, fid, time.time_ns()), camera=cam, left=img, right=img)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--source", required=True)
    parser.add_argument("--frames", type=int, default=0)
    parser.add_argument("--rate", type=float, default=20.0)
    parser.add_argument("--query-config", default=None, metavar="SERVICE")
    parser.add_argument("--gain", type=float, default=3.0, help="the value the config update sets")
    parser.add_argument("--hold", type=float, default=0.0, help="seconds to stay on the bus at the end")
    add_bus_arguments(parser)
    args = parser.parse_args()
    opts = options_from_args(args)
    session = open_session(opts)
    try:
        token = session.liveliness().declare_token(
            streams.key(opts.vehicle, "alive", service="probe", instance=args.source))
        if args.frames:
            pub = session.declare_publisher(streams.key(opts.vehicle, "camera.stereo"),
                                            congestion_control=zenoh.CongestionControl.BLOCK)
            for fid in range(args.frames):
                pub.put(encode(frame(args.source, fid)))
                time.sleep(1.0 / args.rate)
        if args.query_config:
            update = m.ConfigUpdate(args.query_config, 1, {"gain": args.gain}, f"probe-{args.source}")
            replies = session.get(streams.key(opts.vehicle, "config", service=args.query_config),
                                  payload=encode(update), timeout=3.0)
            acks = []
            for r in replies:
                if r.ok is None:
                    continue
                try:
                    ack = decode(r.ok.payload.to_bytes(), m.ConfigAck)
                    acks.append({"accepted": ack.accepted, "gain": ack.config.get("gain")})
                except ProtoError as exc:
                    acks.append({"bad": exc.kind})
            print(json.dumps({"event": "replies", "acks": acks}), flush=True)
        time.sleep(args.hold)
        token.undeclare()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
