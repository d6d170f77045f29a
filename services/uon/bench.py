"""`lostcargo bench` section uon: onnxruntime inference and UON stixel extraction timings."""

from __future__ import annotations

import time

import numpy as np

from proto.messages import CameraModel
from services.common.geometry import LAF_CAMERA_2048, road_disparity
from services.uon.config import FLOAT_MODEL, INT8_MODEL, PAPER_STIXELS


def _median_ms(fn, repetitions: int, warmup: int = 2) -> tuple[float, float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repetitions):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), float(np.percentile(times, 90))


def _scene(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, CameraModel]:
    """A road-like test image and its flat-road disparity (timings do not depend on content much,
    but the stixel step does depend on how many obstacle runs there are: the synthetic argmax below
    has a realistic handful)."""
    cam = LAF_CAMERA_2048.scaled(width)
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    v = np.arange(height, dtype=np.float64)[:, None]
    disp = np.clip(road_disparity(v, cam), 0, None).astype(np.float32) * np.ones((1, width), np.float32)
    return img, disp, cam


def bench_uon(model_path: str | None = None, repetitions: int = 20, width: int = 1024, height: int = 512,
              intra_op_threads: int = 2, stixel_width: int = PAPER_STIXELS["stixel_width"]) -> dict:
    """Median timings (ms) of the UON channel at ``width`` x ``height`` on this machine's CPU/GPU."""
    from services.uon.config import UonConfig, resolve_model_path
    from services.uon.inference import load_checked
    from services.uon.labels import BACKGROUND, FREE, OBSTACLE
    from services.uon.stixels import argmax3, uon_stixels

    cfg = UonConfig(intra_op_threads=intra_op_threads, input_width=width, stixel_width=stixel_width)
    path = resolve_model_path(model_path or cfg.model_path)
    model = load_checked(path, cfg.providers, (cfg.intra_op_threads, cfg.inter_op_threads), width)
    img, disp, cam = _scene(width, height)
    infer_med, infer_p90 = _median_ms(lambda: model.predict(img, width), repetitions)
    probs = model.predict(img, width)

    # an argmax with road, background and a dozen obstacle blobs of various sizes
    argmax = np.full((height, width), BACKGROUND, np.uint8)
    argmax[height // 2:] = FREE
    rng = np.random.default_rng(1)
    for _ in range(12):
        h, w = rng.integers(2, 40), rng.integers(3, 60)
        y, x = rng.integers(height // 2, height - h), rng.integers(0, width - w)
        argmax[y:y + h, x:x + w] = OBSTACLE
    stix_med, stix_p90 = _median_ms(lambda: uon_stixels(argmax, disp, cam, stixel_width, probs), repetitions)
    full_med, _ = _median_ms(lambda: uon_stixels(argmax3(probs), disp, cam, stixel_width, probs), repetitions)
    n_stixels = len(uon_stixels(argmax, disp, cam, stixel_width, probs)["u"])
    argmax_med, _ = _median_ms(lambda: argmax3(probs), repetitions)
    bands = bench_bands(model, cfg, repetitions)
    check = bench_check(repetitions)
    int8 = bench_int8(repetitions=repetitions)
    return {
        "model": str(path),
        "providers": model.providers,
        "input_size": f"{width}x{height}",
        "intra_op_threads": intra_op_threads,
        "repetitions": repetitions,
        "inference_median_ms": round(infer_med, 2),
        "inference_p90_ms": round(infer_p90, 2),
        "argmax_median_ms": round(argmax_med, 2),
        "stixels_median_ms": round(stix_med, 3),
        "stixels_p90_ms": round(stix_p90, 3),
        "stixels_count": n_stixels,
        "argmax_and_stixels_median_ms": round(full_med, 3),
        **bands,
        **check,
        **int8,
    }


def bench_bands(model, cfg, repetitions: int) -> dict:
    """The heat map of a 2048x1024 input, two ways, in the same run: the whole image at the model's
    processing width (today's default) and the bands view (far band native, near band halved)."""
    from services.uon.pipeline import heatmap_probs

    img, _, cam = _scene(2048, 1024)
    full = cfg.model_copy(update={"view": "full"})
    banded = cfg.model_copy(update={"view": "bands"})
    f_med, _ = _median_ms(lambda: heatmap_probs(model, img, cam, full), repetitions)
    b_med, b_p90 = _median_ms(lambda: heatmap_probs(model, img, cam, banded), repetitions)
    return {"heatmap_2048_full_at_input_width_median_ms": round(f_med, 2),
            "heatmap_2048_bands_median_ms": round(b_med, 2), "heatmap_2048_bands_p90_ms": round(b_p90, 2)}


def bench_check(repetitions: int, n_boxes: int = 30) -> dict:
    """The geometric check of UON stixels (services/uon/verify.py) on a 2048x1024 pair: ``n_boxes``
    stixels 8 px wide and 5-60 rows tall standing on road rows (about what a test2048 frame gives at
    the default min_confidence; its cost follows the boxes' pixels, not the image content)."""
    from services.common.stixels import make_columns
    from services.uon.config import UonConfig
    from services.uon.pipeline import check_stixels
    from services.uon.verify import warm_up

    img, _, cam = _scene(2048, 1024, seed=2)
    rng = np.random.default_rng(3)
    foot = rng.integers(int(cam.v0) + 40, 1000, n_boxes)
    height = rng.integers(5, 61, n_boxes)
    cols = make_columns(n_boxes, u=rng.integers(100, 1900, n_boxes), width=np.full(n_boxes, 8),
                        v_top=np.maximum(foot - height + 1, 0), v_bottom=foot)
    cfg = UonConfig()
    warm_up()
    med, p90 = _median_ms(lambda: check_stixels(cols, img, img[..., 0], cam, cfg), repetitions)
    return {"check_2048_median_ms": round(med, 2), "check_2048_p90_ms": round(p90, 2), "check_boxes": n_boxes}


def interleaved_wall_cpu_ms(fns: dict, repetitions: int, warmup: int = 2) -> dict[str, tuple[float, float]]:
    """Median wall and median process-CPU ms of each function in ``fns``, called in turn in every
    repetition (so a change of load on the shared machine hits all of them alike)."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    wall: dict = {k: [] for k in fns}
    cpu: dict = {k: [] for k in fns}
    for _ in range(repetitions):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[k].append((time.perf_counter() - t0) * 1e3)
            cpu[k].append((time.process_time() - c0) * 1e3)
    return {k: (float(np.median(wall[k])), float(np.median(cpu[k]))) for k in fns}


def bench_int8(float_path: str | None = None, int8_path: str | None = None, repetitions: int = 15) -> dict:
    """The float and the int8 UON model on a 2048x1024 input, one onnxruntime thread, interleaved in
    one run: median wall and CPU ms of the heat map in the full view (at the config's input_width)
    and in the bands view. ``int8_path`` defaults to the file ``services.uon.quantize`` writes (config.INT8_MODEL)."""
    import os

    from services.uon.config import UonConfig, resolve_model_path
    from services.uon.inference import load_checked
    from services.uon.pipeline import heatmap_probs

    cfg = UonConfig(intra_op_threads=1, inter_op_threads=1)
    paths = {"float": resolve_model_path(float_path or FLOAT_MODEL),
             "int8": resolve_model_path(int8_path or INT8_MODEL)}
    if not paths["int8"].is_file():
        return {"int8_skipped": f"no int8 model at {paths['int8']} (lostcargo quantize --calib DIR ...)"}
    models = {k: load_checked(p, ["CPUExecutionProvider"], (1, 1), cfg.input_width) for k, p in paths.items()}
    img, _, cam = _scene(2048, 1024)
    out: dict = {"int8_model": str(paths["int8"]), "int8_input_size": "2048x1024", "int8_threads": 1,
                 "int8_load_avg_1m_before": round(os.getloadavg()[0], 2)}
    fns = {}
    for view in ("full", "bands"):
        c = cfg.model_copy(update={"view": view})
        for name, model in models.items():
            fns[f"{name}_{view}"] = lambda model=model, c=c: heatmap_probs(model, img, cam, c)
    for key, (wall, cpu) in interleaved_wall_cpu_ms(fns, repetitions).items():
        out[f"{key}_wall_median_ms"] = round(wall, 2)
        out[f"{key}_cpu_median_ms"] = round(cpu, 2)
    out["int8_load_avg_1m_after"] = round(os.getloadavg()[0], 2)
    return out
