"""A test process standing in for the pipeline's ends: camera frames and fused stixels with known content.

Publishes ``camera.stereo`` (a flat grey image) and ``fusion.stixels`` (three stixels at 8, 30 and
80 m in known places) for every frame at ``--rate`` Hz, so the live view has something exact to draw.
Run as ``python -m tests.gateway.feed --connect E``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from proto import messages as m
from proto import streams
from proto.schema import encode
from services.common.bus import add_bus_arguments, open_session, options_from_args

WIDTH, HEIGHT, GREY = 512, 256, 128
# (u, width, v_top, v_bottom, distance_m)
STIXELS = [(40, 16, 150, 200, 8.0), (240, 16, 130, 160, 30.0), (420, 16, 120, 135, 80.0)]


def frames(fid: int) -> tuple[m.StereoFrame, m.StixelFrame]:
    img = np.full((HEIGHT, WIDTH, 3), GREY, np.uint8)
    cam = m.CameraModel(fx=567.0, fy=567.0, u0=WIDTH / 2, v0=HEIGHT / 2, baseline_m=0.22, height_m=1.18,
                        pitch_rad=0.05, width=WIDTH, height=HEIGHT)
    header = m.Header("feed", fid, time.time_ns())
    cols = {"u": [s[0] for s in STIXELS], "width": [s[1] for s in STIXELS], "v_top": [s[2] for s in STIXELS],
            "v_bottom": [s[3] for s in STIXELS], "distance_m": [s[4] for s in STIXELS],
            "disparity": [567.0 * 0.22 / s[4] for s in STIXELS], "confidence": [0.9] * len(STIXELS),
            "channels": [m.CHANNEL_UON | m.CHANNEL_FPHT] * len(STIXELS)}
    fused = m.StixelFrame.from_columns(header, "fusion", 16, cols, method="prob")
    return m.StereoFrame(header=header, camera=cam, left=img, right=img), fused


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rate", type=float, default=5.0)
    add_bus_arguments(parser)
    args = parser.parse_args()
    opts = options_from_args(args)
    session = open_session(opts)
    try:
        cam_key, fused_key = streams.key(opts.vehicle, "camera.stereo"), streams.key(opts.vehicle, "fusion.stixels")
        fid = 0
        while True:
            stereo, fused = frames(fid)
            session.put(cam_key, encode(stereo))
            session.put(fused_key, encode(fused))
            fid += 1
            time.sleep(1.0 / args.rate)
    except KeyboardInterrupt:
        return 0
    finally:
        session.close()


if __name__ == "__main__":
    raise SystemExit(main())
