"""The sending side of the bus bench, run as its own process.

``--paced HZ`` sends frames at a fixed rate so the receiver measures hop latency without queueing;
``--flood`` sends back to back so it measures throughput.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import zenoh

from proto import messages as m
from proto import streams
from proto.schema import encode
from services.common.bus import add_bus_arguments, open_session, options_from_args


def stereo_frame(fid: int, width: int = 1024, height: int = 512) -> m.StereoFrame:
    rng = np.random.default_rng(fid)
    img = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    cam = m.CameraModel(fx=width * 1.1, fy=width * 1.1, u0=width / 2, v0=height / 2, baseline_m=0.22,
                        height_m=1.18, pitch_rad=0.05, width=width, height=height)
    return m.StereoFrame(header=m.Header("bench", fid, time.time_ns()), camera=cam, left=img, right=img.copy())


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--paced", type=float, default=0.0, help="frames per second (0 = flood)")
    add_bus_arguments(parser)
    args = parser.parse_args()
    opts = options_from_args(args)
    session = open_session(opts)
    try:
        pub = session.declare_publisher(streams.key(opts.vehicle, "camera.stereo"),
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 15
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)
        frame = stereo_frame(0)
        for fid in range(args.frames):
            frame.header = m.Header("bench", fid, time.time_ns())
            pub.put(encode(frame))
            if args.paced:
                time.sleep(1.0 / args.paced)
        time.sleep(0.5)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
