"""`lostcargo bench fpht`: FPHT time at 1024×512 (SGM computed beforehand, not timed)."""

from __future__ import annotations

import os
import time

import numpy as np


def bench_fpht(frames: int = 20, repeats: int = 3, data: str | None = None) -> dict:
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
    grid, _ = evaluate_patches(*prepare_images(left, right, disp.shape), disp, cam, cfg)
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
