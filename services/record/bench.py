"""`lostcargo bench record`: what recording costs per camera frame, medians over repetitions."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path


def _frame_payloads(width: int, count: int) -> list[bytes]:
    """Camera payloads of one rendered scene with its ground truth, frame ids 0…count-1."""
    import numpy as np

    from proto import messages as m
    from proto.schema import encode
    from services.camera.synth.render import render
    from services.camera.synth.scene import random_camera, random_scene

    scene = render(random_scene(np.random.default_rng(7), "test"), random_camera(np.random.default_rng(8), width))
    gt = m.GroundTruth(labels=scene.labels, instances=scene.instances, disparity=scene.disparity)
    return [encode(m.StereoFrame(header=m.Header("bench", i, time.time_ns()), camera=scene.camera, left=scene.left,
                                 right=scene.right, ground_truth=gt)) for i in range(count)]


def bench_record(width: int = 1024, repeats: int = 20) -> dict:
    """Milliseconds to record one camera.stereo payload (with its Foxglove image) per compression."""
    from proto import streams
    from services.record.writer import COMPRESSIONS, Recorder

    payloads = _frame_payloads(width, repeats)
    key = streams.key("ego", "camera.stereo")
    out: dict = {"frame_payload_mb": round(len(payloads[0]) / 1e6, 2), "repeats": repeats, "width": width}
    with tempfile.TemporaryDirectory() as root:
        for comp in COMPRESSIONS:
            rec = Recorder(Path(root) / f"{comp}.mcap", "ego", compression=comp)
            times = []
            for i, payload in enumerate(payloads):
                t0 = time.perf_counter()
                rec.add("camera.stereo", key, payload, i)
                times.append(time.perf_counter() - t0)
            rec.finish()
            out[f"{comp}_add_ms"] = round(statistics.median(times) * 1000, 1)
            out[f"{comp}_file_mb_per_frame"] = round(rec.path.stat().st_size / 1e6 / repeats, 2)
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(bench_record(), indent=2))
