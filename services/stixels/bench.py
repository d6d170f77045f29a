"""`lostcargo bench stixels`: time of the two Stixel baselines per 1024 × 512 frame.

Frames are rendered with the project's renderer (``simple_scene``: a car-sized box, a small box,
flat / crest / sag roads) and their disparity comes from our SGM (the input the baselines get in
`lostcargo eval`). The heat map for Semantic Stixels is made from the render's labels (0.8 on the
labelled class, 0.1 on the others): the DP's work does not depend on the values, and the bench must
not depend on a trained network. Without the renderer the frames are synthetic disparities (a
flat road with boxes, noise, outliers and holes); ``frames_source`` says which.

Figures (medians over ``repeat`` runs on every frame, after one warm-up run that also loads the
compiled kernels): ``stixels_ms``, ``semantic_stixels_ms`` (wall time of the whole
:func:`stixel_world` call: road fit, cells, DP, stixels), ``road_ms`` (the road profile alone), and
``*_cpu_ms`` (process CPU time: the cost when the cores are shared with other work). The
kernel is single-threaded; ``load_avg_1m`` says how busy the machine was.
"""

from __future__ import annotations

import os
import time

import numpy as np

from services.common.geometry import LAF_CAMERA_2048, disparity_px, road_disparity
from services.stixels.config import StixelWorldConfig
from services.stixels.dp import stixel_world
from services.stixels.road import estimate_road

W, H = 1024, 512


def _rendered_frames():
    from services.camera.synth.render import render
    from services.camera.synth.scene import simple_scene
    from services.stereo.config import StereoConfig
    from services.stereo.sgm import compute_disparity

    cam = LAF_CAMERA_2048.scaled(W)
    car = dict(shape="box", distance_m=18.0, lateral_m=0.5, width_m=1.8, height_m=1.5, depth_m=1.0)
    small = dict(shape="box", distance_m=30.0, lateral_m=-1.5, width_m=0.4, height_m=0.3, depth_m=0.3)
    frames = []
    for profile in ("flat", "crest", "sag"):
        r = render(simple_scene(obstacles=[car, small], profile=profile), cam, noise_sigma=1.0, seed=1)
        disp, cp = compute_disparity(r.left, r.right, cam, StereoConfig(processing_width=W))
        probs = np.full((3, H, W), 0.1, np.float32)
        cls = np.where(r.labels == 1, 0, np.where(r.labels >= 2, 1, 2))
        np.put_along_axis(probs, cls[None].astype(np.int64), 0.8, axis=0)
        frames.append((disp, cp, probs))
    return frames, "rendered (simple_scene flat/crest/sag, SGM disparity)"


def _synthetic_frames(n: int = 3):
    rng = np.random.default_rng(0)
    cam = LAF_CAMERA_2048.scaled(W)
    road = np.maximum(road_disparity(np.arange(H, dtype=float), cam), 0.0)
    frames = []
    for i in range(n):
        d = np.repeat(road[:, None], W, axis=1)
        probs = np.full((3, H, W), 0.1, np.float32)
        probs[0] = 0.8
        for _ in range(4):
            z = rng.uniform(8, 60)
            dz = float(disparity_px(z, cam))
            foot = int(np.argmin(np.abs(road - dz)))
            rows = int(rng.uniform(0.2, 1.6) * cam.fy / z)
            u0 = int(rng.integers(0, W - 80))
            d[max(foot - rows, 0): foot + 1, u0: u0 + int(rng.integers(8, 80))] = dz
        d = d + rng.normal(0, 0.4, d.shape)
        out = rng.random(d.shape) < 0.05
        d[out] = rng.uniform(0, 60, out.sum())
        d[rng.random(d.shape) < 0.1] = 0
        d[road <= 0] = 0
        frames.append((np.clip(d, 0, None).astype(np.float32), cam, probs))
    return frames, "synthetic disparities (renderer unavailable)"


def _times_ms(fn, repeat: int) -> tuple[list[float], list[float]]:
    """Wall and process CPU time (all threads) of ``repeat`` calls, ms."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return wall, cpu


def bench_stixels(repeat: int = 10, cfg: StixelWorldConfig | None = None) -> dict:
    cfg = cfg or StixelWorldConfig()
    try:
        frames, source = _rendered_frames()
    except ImportError:
        frames, source = _synthetic_frames()
    t0 = time.perf_counter()
    stixel_world(frames[0][0], frames[0][1], cfg, frames[0][2])  # loads / compiles the kernels
    stixel_world(frames[0][0], frames[0][1], cfg)
    first_s = time.perf_counter() - t0
    plain, sem, road = ([], []), ([], []), ([], [])
    n_plain, n_sem = [], []
    for disp, cam, probs in frames:
        for acc, fn in ((plain, lambda: stixel_world(disp, cam, cfg)),
                        (sem, lambda: stixel_world(disp, cam, cfg, probs)),
                        (road, lambda: estimate_road(disp, cam, cfg))):
            wall, cpu = _times_ms(fn, repeat)
            acc[0].extend(wall)
            acc[1].extend(cpu)
        n_plain.append(len(stixel_world(disp, cam, cfg)["u"]))
        n_sem.append(len(stixel_world(disp, cam, cfg, probs)["u"]))

    def med(x):
        return round(float(np.median(x)), 2)

    return {
        "stixels_ms": med(plain[0]),
        "semantic_stixels_ms": med(sem[0]),
        "road_ms": med(road[0]),
        # process CPU time: what the work costs when the cores are shared with other work
        "stixels_cpu_ms": med(plain[1]),
        "semantic_stixels_cpu_ms": med(sem[1]),
        "frame_width_px": W, "frame_height_px": H,
        "frames": len(frames), "repeat": repeat, "runs_per_variant": len(plain[0]),
        "frames_source": source,
        "stixel_width_px": cfg.stixel_width, "row_step_px": cfg.row_step,
        "obstacle_stixels_per_frame_median": float(np.median(n_plain)),
        "semantic_obstacle_stixels_per_frame_median": float(np.median(n_sem)),
        "first_call_s": round(first_s, 2),
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }
