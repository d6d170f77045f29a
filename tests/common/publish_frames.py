"""Publishes N stereo frames of W×H on camera.stereo as fast as the bus takes them (a test process)."""

from __future__ import annotations

import argparse
import time

import numpy as np
import zenoh

from proto import messages as m
from proto import streams
from proto.schema import encode
from services.common.bus import add_bus_arguments, open_session, options_from_args


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--width", type=int, default=1024)
    parser.add_argument("--height", type=int, default=512)
    parser.add_argument("--wait-subscriber", type=float, default=10.0)
    add_bus_arguments(parser)
    args = parser.parse_args()
    opts = options_from_args(args)
    session = open_session(opts)
    try:
        key = streams.key(opts.vehicle, "camera.stereo")
        pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + args.wait_subscriber
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.05)
        rng = np.random.default_rng(1)
        left = rng.integers(0, 255, (args.height, args.width, 3), dtype=np.uint8)
        cam = m.CameraModel(fx=1134.0, fy=1134.0, u0=args.width / 2, v0=args.height / 2, baseline_m=0.22,
                            height_m=1.18, pitch_rad=0.05, width=args.width, height=args.height)
        for fid in range(args.frames):
            frame = m.StereoFrame(header=m.Header("pub", fid, time.time_ns()), camera=cam, left=left, right=left)
            pub.put(encode(frame))
        time.sleep(0.5)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
