"""`lostcargo bench` section for the data layer: render and read timings (medians over repetitions)."""

from __future__ import annotations

import statistics
import tempfile
import time

import numpy as np


def _median_s(fn, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_synth(repeats: int = 3) -> dict:
    """Seconds per rendered frame (random 1024×512 scenes, simple 512×256 scenes) and per read frame."""
    from services.camera.laf import FrameRef, LafDataset, write_frame
    from services.camera.synth.render import render
    from services.camera.synth.scene import random_camera, random_scene, simple_scene
    from services.camera.synth_command import frame_seed
    from services.common.geometry import LAF_CAMERA_2048

    frames = []
    for i in range(repeats):
        fs = frame_seed(0, "test", i)
        frames.append((random_scene(np.random.default_rng(fs), "test"), random_camera(np.random.default_rng([fs, 1]), 1024)))
    it = iter(frames * 2)
    random_s = _median_s(lambda: render(*next(it)), repeats)
    simple = simple_scene(obstacles=[dict(shape="box", distance_m=20, lateral_m=0, width_m=0.3, height_m=0.2, depth_m=0.3)])
    cam512 = LAF_CAMERA_2048.scaled(512)
    simple_s = _median_s(lambda: render(simple, cam512), repeats)
    r = render(*frames[0])
    with tempfile.TemporaryDirectory() as root:
        ref = FrameRef("bench", 0, 0)
        write_frame(root, "test", ref, left=r.left, right=r.right, camera=r.camera, disparity=r.disparity,
                    labels=r.labels, instances=r.instances, objects=r.objects)
        ds = LafDataset(root, "test")
        read_s = _median_s(lambda: ds.load(ref), repeats)
    return {
        "render_random_1024x512_s": round(random_s, 3),
        "render_simple_512x256_s": round(simple_s, 3),
        "read_frame_1024x512_ms": round(read_s * 1000, 1),
        "repeats": repeats,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_synth(), indent=1))
