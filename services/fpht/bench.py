"""`lostcargo bench fpht`: FPHT time at 1024×512 (one grid) and at 2048×1024 input (two bands,
with SGM + FPHT per frame beside one full-frame OpenCV SGBM call, all in the same run)."""

from __future__ import annotations

import os
import time

import cv2
import numpy as np


def bench_fpht(frames: int = 20, repeats: int = 3, data: str | None = None) -> dict:
    out = bench_fpht_1024(frames, repeats, data)
    out["at_2048"] = bench_fpht_2048()
    return out


def bench_fpht_1024(frames: int = 20, repeats: int = 3, data: str | None = None) -> dict:
    """Median time of :func:`services.fpht.detector.detect` over frames × repeats at 1024×512.

    Wall time (``fpht_median_ms``) and the process's CPU time (``fpht_median_cpu_ms``); on a
    shared machine the wall time grows with the load (``load_avg_1m``), the CPU time much less.
    """
    from services.fpht.config import FphtConfig
    from services.fpht.detector import detect, evaluate_patches, prepare_images
    from services.stereo.bench import bench_frames
    from services.stereo.config import StereoConfig
    from services.stereo.sgm import compute_disparity

    pairs, source = bench_frames(frames, data)
    scfg, cfg = StereoConfig(processing_width=1024), FphtConfig()
    inputs = [(left, right, *compute_disparity(left, right, cam, scfg)) for left, right, cam, _, _ in pairs]
    detect(*inputs[0], cfg)  # warm-up
    ms, cpu, stixels = [], [], []
    for _ in range(repeats):
        for left, right, disp, cam in inputs:
            c0, t0 = time.process_time(), time.perf_counter()
            cols = detect(left, right, disp, cam, cfg)
            ms.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
            stixels.append(len(cols["u"]))
    left, right, disp, cam = inputs[0]
    grid, _, _, _ = evaluate_patches(*prepare_images(left, right, disp.shape), disp, cam, cfg)
    return {
        "frames": len(inputs),
        "repeats": repeats,
        "timed_runs": len(ms),
        "source": source,
        "size_px": [1024, 512],
        "patches": int(grid.shape[0] * grid.shape[1]),
        "fpht_median_ms": round(float(np.median(ms)), 2),
        "fpht_p90_ms": round(float(np.percentile(ms, 90)), 2),
        "fpht_median_cpu_ms": round(float(np.median(cpu)), 2),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "stixels_per_frame_median": float(np.median(stixels)),
    }


def bench_fpht_2048(frames: int = 10, repeats: int = 2, data: str | None = None) -> dict:
    """Per frame at 2048×1024 input: the stereo step (two bands), the FPHT step (two bands), their
    sum, and one full-frame SGBM call (3-way, 128 disparities) for reference; medians in ms, wall
    and (``*_median_cpu_ms``) the process's CPU time."""
    from proto import messages as m
    from services.fpht.config import FphtConfig
    from services.fpht.step import fpht_columns
    from services.stereo.bench import bench_frames, full_frame_matcher
    from services.stereo.sgm import compute_disparity
    from services.stereo.step import StereoStep

    pairs, source = bench_frames(frames, data, width=2048)
    if not pairs:
        return {"error": "no 2048×1024 frames"}
    step, cfg = StereoStep(), FphtConfig()
    full_cfg, full = full_frame_matcher()
    ms = {"sgm": [], "fpht": [], "sgm_plus_fpht": [], "full_frame_sgbm": []}
    # the process's CPU beside the wall time: OpenCV runs SGBM on every core here, while each
    # service process is pinned to one thread (services.common.runtime.pin_threads)
    cpu = {"sgm": [], "fpht": [], "sgm_plus_fpht": []}
    counts: dict[str, list[int]] = {}
    for r in range(repeats):
        for i, (left, right, cam, _, _) in enumerate(pairs):
            frame = m.StereoFrame(header=m.Header(source="bench", frame_id=i, stamp_ns=0), camera=cam,
                                  left=left, right=right)
            c0, t0 = time.process_time(), time.perf_counter()
            disp = step(frame)
            c1, t1 = time.process_time(), time.perf_counter()
            _, diag = fpht_columns(frame, disp, cfg)
            c2, t2 = time.process_time(), time.perf_counter()
            compute_disparity(left, right, cam, full_cfg, full)
            t3 = time.perf_counter()
            for k, v in zip(ms, (t1 - t0, t2 - t1, t2 - t0, t3 - t2)):
                ms[k].append(v * 1e3)
            for k, v in zip(cpu, (c1 - c0, c2 - c1, c2 - c0)):
                cpu[k].append(v * 1e3)
            if r == 0:
                for band, d in diag.items():
                    for k, v in d.as_dict().items():
                        counts.setdefault(f"{band}_{k}", []).append(v)
    return {
        "frames": len(pairs), "repeats": repeats, "source": source, "size_px": [2048, 1024],
        **{f"{k}_median_ms": round(float(np.median(v)), 2) for k, v in ms.items()},
        **{f"{k}_p90_ms": round(float(np.percentile(v, 90)), 2) for k, v in ms.items()},
        **{f"{k}_median_cpu_ms": round(float(np.median(v)), 2) for k, v in cpu.items()},
        "opencv_threads": cv2.getNumThreads(),
        "per_frame_median": {k: float(np.median(v)) for k, v in counts.items()},
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }
