"""`lostcargo bench record`: what recording costs per camera frame, medians over repetitions."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path


def _frame_payloads(width: int, count: int) -> list[list[tuple[str, bytes]]]:
    """Per camera frame (ids 0…count-1, one rendered scene) what the camera publishes of it: the
    camera.stereo payload (right image grey, as shipped) and the camera.truth payload."""
    import numpy as np

    from proto import messages as m
    from proto.schema import encode
    from services.camera.synth.render import render
    from services.camera.synth.scene import random_camera, random_scene
    from services.stereo.sgm import to_grey

    scene = render(random_scene(np.random.default_rng(7), "test"), random_camera(np.random.default_rng(8), width))
    right = to_grey(scene.right, "right")
    out = []
    for i in range(count):
        header = m.Header("bench", i, time.time_ns())
        out.append([("camera.stereo", encode(m.StereoFrame(header=header, camera=scene.camera, left=scene.left,
                                                           right=right))),
                    ("camera.truth", encode(m.CameraTruth(header=header, labels=scene.labels,
                                                          instances=scene.instances, disparity=scene.disparity)))])
    return out


def bench_record(width: int = 1024, repeats: int = 20) -> dict:
    """Milliseconds to record one camera frame (camera.stereo with its Foxglove image, and its
    camera.truth) per compression."""
    from proto import streams
    from services.record.writer import COMPRESSIONS, Recorder

    frames = _frame_payloads(width, repeats)
    out: dict = {"frame_payload_mb": round(sum(len(p) for _, p in frames[0]) / 1e6, 2),
                 "payload_mb": {name: round(len(p) / 1e6, 2) for name, p in frames[0]},
                 "repeats": repeats, "width": width}
    with tempfile.TemporaryDirectory() as root:
        for comp in COMPRESSIONS:
            rec = Recorder(Path(root) / f"{comp}.mcap", "ego", compression=comp)
            times = []
            for i, frame in enumerate(frames):
                t0 = time.perf_counter()
                for name, payload in frame:
                    rec.add(name, streams.key("ego", name), payload, i)
                times.append(time.perf_counter() - t0)
            rec.finish()
            out[f"{comp}_add_ms"] = round(statistics.median(times) * 1000, 1)
            out[f"{comp}_file_mb_per_frame"] = round(rec.path.stat().st_size / 1e6 / repeats, 2)
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(bench_record(), indent=2))
