"""Small real messages for the recording tests: stereo frames, their ground truth, stixel frames."""

from __future__ import annotations

import numpy as np

from proto import messages as m
from proto import streams
from proto.schema import encode

W, H = 64, 32


def _camera() -> m.CameraModel:
    return m.CameraModel(fx=70.0, fy=70.0, u0=W / 2, v0=H / 2, baseline_m=0.2, height_m=1.2, pitch_rad=0.05,
                         width=W, height=H)


def _header(fid: int, stamp_ns: int | None = None) -> m.Header:
    return m.Header("test", fid, stamp_ns if stamp_ns is not None else 1_700_000_000_000_000_000 + fid * 100_000_000)


def stereo(fid: int, stamp_ns: int | None = None) -> m.StereoFrame:
    rng = np.random.default_rng(fid)
    left = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    return m.StereoFrame(header=_header(fid, stamp_ns), camera=_camera(), left=left,
                         right=np.ascontiguousarray(np.roll(left, 2, axis=1)[:, :, 1]))


def truth(fid: int, stamp_ns: int | None = None) -> m.CameraTruth:
    """The camera.truth of frame ``fid``: an obstacle whose place depends on the frame."""
    labels = np.ones((H, W), np.uint8)
    labels[20:24, 30 + fid % 8:34 + fid % 8] = 2
    instances = np.where(labels == 2, 2001, 0).astype(np.int32)
    return m.CameraTruth(header=_header(fid, stamp_ns), labels=labels, instances=instances,
                         disparity=np.full((H, W), 3.5, np.float32))


def stixels(fid: int, producer: str = "fusion", n: int = 3) -> m.StixelFrame:
    header = stereo(fid).header
    return m.StixelFrame.from_columns(header, producer, 8, {
        "u": [8 * i for i in range(n)], "width": [8] * n, "v_top": [10 + i for i in range(n)],
        "v_bottom": [20] * n, "distance_m": [30.0] * n})


def key(name: str, vehicle: str = "ego") -> str:
    return streams.key(vehicle, name)


def traffic(n: int) -> list[tuple[str, str, bytes]]:
    """``(stream, key, payload)`` of ``n`` frames: a stereo frame, its truth, then its fused stixels."""
    out = []
    for fid in range(n):
        out.append(("camera.stereo", key("camera.stereo"), encode(stereo(fid))))
        out.append(("camera.truth", key("camera.truth"), encode(truth(fid))))
        out.append(("fusion.stixels", key("fusion.stixels"), encode(stixels(fid))))
    return out
