"""`lostcargo bench stereo`: SGM time at 1024×512 and its accuracy on rendered test scenes."""

from __future__ import annotations

import os
import time
from pathlib import Path

import cv2
import numpy as np

DEFAULT_DATA = "data/synth"
DEFAULT_DATA_2048 = "data/test2048"  # 2048×1024 renders ($LOSTCARGO_BENCH_DATA_2048)


def bench_frames(frames: int, data: str | None = None, width: int = 1024):
    """Up to ``frames`` rendered test frames (left, right, camera, gt disparity, labels) at ``width``.

    From a Lost and Found style folder (``data``, $LOSTCARGO_BENCH_DATA or data/synth, split
    test) when it exists, else rendered in-process (random test scenes, slower).
    """
    if data is None:
        data = (os.environ.get("LOSTCARGO_BENCH_DATA", DEFAULT_DATA) if width == 1024
                else os.environ.get("LOSTCARGO_BENCH_DATA_2048", DEFAULT_DATA_2048))
    root = Path(data)
    out = []
    if (root / "leftImg8bit" / "test").is_dir():
        from services.camera.laf import LafDataset

        ds = LafDataset(root, "test")
        for ref in ds.frames()[:frames]:
            f = ds.load(ref)
            if f.camera.width == width and f.disparity is not None:
                out.append((f.left, f.right, f.camera, f.disparity, f.labels))
    if out:
        return out, str(root)
    from services.camera.synth.render import render
    from services.camera.synth.scene import random_camera, random_scene

    for i in range(frames if width <= 1024 else min(frames, 3)):  # a 2048 render takes ~20 s
        rng = np.random.default_rng(7000 + i)
        spec, cam = random_scene(rng, "test"), random_camera(rng, width, width // 2)
        r = render(spec, cam, seed=i)
        out.append((r.left, r.right, cam, r.disparity, r.labels))
    return out, "rendered in-process"


def bench_stereo(frames: int = 20, data: str | None = None) -> dict:
    """The 1024×512 figures (:func:`bench_stereo_1024`) and the 2048 bands (:func:`bench_bands`)."""
    out = bench_stereo_1024(frames, data)
    out["at_2048"] = bench_bands()
    return out


def bench_stereo_1024(frames: int = 20, data: str | None = None) -> dict:
    """Median SGM time at 1024×512 over ``frames`` frames, bad-3 and mean error on valid ground truth.

    Accuracy counts the rows SGM matches (below the horizon margin, see StereoConfig). bad3_pct
    is the share of valid-ground-truth pixels with |error| > 3 px or no SGM value;
    bad3_where_valid_pct the share with |error| > 3 px among pixels where SGM has a value;
    mean_abs_err_px the mean |error| where both are valid.
    """
    from services.stereo.config import StereoConfig
    from services.stereo.sgm import compute_disparity, first_row, make_matcher

    cfg = StereoConfig(processing_width=1024)
    matcher = make_matcher(cfg)
    pairs, source = bench_frames(frames, data)
    compute_disparity(pairs[0][0], pairs[0][1], pairs[0][2], cfg, matcher)  # warm-up (allocations)
    cpu, ms, bad, holes, n_gt, abs_err, n_both, road_err, bad_both = [], [], 0, 0, 0, 0.0, 0, [], 0
    for left, right, cam, gt, labels in pairs:
        c0, t0 = time.process_time(), time.perf_counter()
        disp, pcam = compute_disparity(left, right, cam, cfg, matcher)
        ms.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
        rows = slice(first_row(pcam, cfg), None)
        g, d, lab = gt[rows], disp[rows], labels[rows]
        valid = g > 0
        both = valid & (d > 0)
        err = np.abs(d - g)
        n_gt += int(valid.sum())
        holes += int((valid & (d <= 0)).sum())
        bad += int((valid & ((d <= 0) | (err > 3))).sum())
        bad_both += int((both & (err > 3)).sum())
        abs_err += float(err[both].sum())
        n_both += int(both.sum())
        road_err.append(float(np.median(err[both & (lab == 1)])) if (both & (lab == 1)).any() else np.nan)
    return {
        "frames": len(pairs),
        "source": source,
        "size_px": [1024, 512],
        "mode": cfg.mode,
        "num_disparities": cfg.num_disparities,
        "sgm_median_ms": round(float(np.median(ms)), 2),
        "sgm_p90_ms": round(float(np.percentile(ms, 90)), 2),
        "sgm_median_cpu_ms": round(float(np.median(cpu)), 2),  # all OpenCV threads together
        "opencv_threads": cv2.getNumThreads(),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "bad3_pct": round(100.0 * bad / max(n_gt, 1), 2),
        "no_value_pct": round(100.0 * holes / max(n_gt, 1), 2),  # incl. the num_disparities-wide left border
        "bad3_where_valid_pct": round(100.0 * bad_both / max(n_both, 1), 2),
        "mean_abs_err_px": round(abs_err / max(n_both, 1), 3),
        "road_median_abs_err_px": round(float(np.nanmedian(road_err)), 3),
    }


def full_frame_matcher():
    """One full-frame OpenCV SGBM call at 2048 px: 3-way, 128 disparities (the reference of issue 13)."""
    from services.stereo.config import StereoConfig
    from services.stereo.sgm import make_matcher

    cfg = StereoConfig(processing_width=2048, num_disparities=128, rows_from_horizon_margin_px=None, bands=False)
    return cfg, make_matcher(cfg)


def bench_bands(frames: int = 10, repeats: int = 2, data: str | None = None) -> dict:
    """SGM at 2048×1024 input: the two bands (each timed) against one full-frame 128-disparity call."""
    import dataclasses

    from services.stereo.config import StereoConfig
    from services.stereo.sgm import (Matchers, _sgm_rows, compute_banded, compute_disparity, far_num_disparities,
                                     pair_to_grey, resize_to, stereo_bands)

    pairs, source = bench_frames(frames, data, width=2048)
    if not pairs:
        return {"error": "no 2048×1024 frames"}
    cfg = StereoConfig()
    matchers = Matchers.of(cfg)
    full_cfg, full = full_frame_matcher()
    ms = {"banded": [], "far_band": [], "near_band": [], "full_frame": []}
    for _ in range(repeats):
        for left, right, cam, _, _ in pairs:
            t0 = time.perf_counter()
            compute_banded(left, right, cam, cfg, matchers)
            ms["banded"].append((time.perf_counter() - t0) * 1e3)
            gl, gr = pair_to_grey(left, right)
            b = stereo_bands(cam, cfg)
            t0 = time.perf_counter()
            nd = far_num_disparities(cam, b.far.v1, cfg.far_disparity_margin_px)
            _sgm_rows(gl, gr, b.far.v0, b.far.v1, matchers.far(nd), cfg)
            ms["far_band"].append((time.perf_counter() - t0) * 1e3)
            pcam = cam.scaled(cfg.processing_width)
            pl, pr = resize_to(gl, pcam.width, pcam.height), resize_to(gr, pcam.width, pcam.height)
            n0 = int(b.near.v0 * cfg.processing_width / cam.width)
            t0 = time.perf_counter()
            _sgm_rows(pl, pr, n0, pcam.height, matchers.near, cfg)
            ms["near_band"].append((time.perf_counter() - t0) * 1e3)
            t0 = time.perf_counter()
            compute_disparity(left, right, cam, full_cfg, full)
            ms["full_frame"].append((time.perf_counter() - t0) * 1e3)
    lay = stereo_bands(pairs[0][2], cfg)
    return {
        "frames": len(pairs), "repeats": repeats, "source": source, "size_px": [2048, 1024],
        "bands": {k: dataclasses.asdict(v) for k, v in (("far", lay.far), ("near", lay.near))},
        "far_num_disparities": far_num_disparities(pairs[0][2], lay.far.v1, cfg.far_disparity_margin_px),
        "near_num_disparities": cfg.num_disparities,
        **{f"{k}_median_ms": round(float(np.median(v)), 2) for k, v in ms.items()},
        "full_frame_mode": full_cfg.mode, "full_frame_num_disparities": full_cfg.num_disparities,
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }
