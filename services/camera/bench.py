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
    """Seconds per rendered frame (random 1024×512 scenes, simple 512×256 scenes); milliseconds per
    frame read from PNGs (with and without the ground truth) and per camera message built from the
    decoded-frame cache (what the camera process pays per frame)."""
    from proto.schema import encode
    from services.camera.config import CameraConfig
    from services.camera.decoded import DecodedFrames
    from services.camera.laf import FrameRef, LafDataset, write_frame
    from services.camera.sources import stereo_message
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
        pixels_s = _median_s(lambda: ds.load(ref, ground_truth=False), repeats)
        # what the camera does per frame: the decoded cache's memory maps into an encoded message
        cache = DecodedFrames(ds, f"{root}/decoded")
        grey = CameraConfig().right_grey  # as the camera publishes by default
        cache.load(ref, right_grey=grey, truth=False)  # decoded once
        publish_s = _median_s(lambda: encode(stereo_message(cache.load(ref, right_grey=grey, truth=False), 0, 0,
                                                            right_grey=grey)), max(repeats, 10))
    return {
        "render_random_1024x512_s": round(random_s, 3),
        "render_simple_512x256_s": round(simple_s, 3),
        "read_frame_1024x512_ms": round(read_s * 1000, 1),
        "read_frame_pixels_only_1024x512_ms": round(pixels_s * 1000, 1),
        "camera_message_from_decoded_cache_1024x512_ms": round(publish_s * 1000, 2),
        "repeats": repeats,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_synth(), indent=1))
