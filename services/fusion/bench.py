"""`lostcargo bench fusion`: time of the fusion per frame (paper: 5 ms on a CPU).

A frame of the default processing size (1024 × 512) with a realistic load: 120 UON and 80 FPHT
stixels of 2-60 rows, half of them duplicates. Two figures:

* ``fusion_core_ms``: AND, OR and Prob (cues, Bayesian combination, threshold) on arrays in memory
  (what `detect` and `eval` run);
* ``fusion_frame_ms``: the node's work on one joined frame of bus messages (uint8 heat map to
  probabilities, input-pixel stixels to the grid and back, the StixelFrame out).
"""

from __future__ import annotations

import time

import numpy as np

from proto import messages as m
from services.common.stixels import make_columns
from services.fusion import core
from services.fusion.config import FusionConfig
from services.fusion.frame import fuse

W, H, IN_W = 1024, 512, 2048


def _frame(seed: int = 0):
    rng = np.random.default_rng(seed)
    cam = m.CameraModel(fx=1134.18, fy=1134.18, u0=524.32, v0=259.64, baseline_m=0.2221, height_m=1.18,
                        pitch_rad=0.05, width=W, height=H)
    rows = np.arange(H, dtype=np.float32)[:, None]
    disp = np.clip((rows - 200.0) * 0.19, 0, None).repeat(W, axis=1).astype(np.float32)
    disp += rng.normal(0, 0.3, disp.shape).astype(np.float32)
    disp[disp < 0.5] = 0
    probs = rng.dirichlet([4, 1, 1], size=(H, W)).astype(np.float32).transpose(2, 0, 1).copy()

    def stixels(n, bits):
        top = rng.integers(230, 480, n)
        return make_columns(n, u=rng.integers(0, W // 8, n) * 8, width=np.full(n, 8), v_top=top,
                            v_bottom=top + rng.integers(2, 60, n), llr=rng.normal(-2, 2, n),
                            n_points=rng.integers(2, 40, n), height_m=rng.uniform(0.02, 0.6, n),
                            channels=np.full(n, bits))

    uon = stixels(120, m.CHANNEL_UON)
    fpht = stixels(80, m.CHANNEL_FPHT)
    fpht["u"][:40], fpht["v_top"][:40], fpht["v_bottom"][:40] = uon["u"][:40], uon["v_top"][:40], uon["v_bottom"][:40]
    return cam, disp, probs, uon, fpht


def _median_ms(fn, repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def bench_fusion(repeat: int = 50) -> dict:
    cfg = FusionConfig()
    cam, disp, probs, uon, fpht = _frame()

    def in_memory():
        core.fuse_and(uon, fpht, cfg)
        core.above_threshold(core.fuse_prob(uon, fpht, probs, disp, cam, cfg), cfg.p_thresh)

    hdr = m.Header("bench", 1, 0)
    s = IN_W / W
    to_input = {k: (v * s).astype(v.dtype) if k in ("u", "width", "v_top", "v_bottom") else v for k, v in uon.items()}
    f_input = {k: (v * s).astype(v.dtype) if k in ("u", "width", "v_top", "v_bottom") else v for k, v in fpht.items()}
    parts = {
        "disparity": m.Disparity(header=hdr, camera=cam, disparity=disp.astype(np.float16), input_width=IN_W),
        "heatmap": m.HeatMap(header=hdr, probs=(probs * 255).round().astype(np.uint8), input_width=IN_W),
        "uon": m.StixelFrame.from_columns(hdr, "uon", 16, to_input),
        "fpht": m.StixelFrame.from_columns(hdr, "fpht", 16, f_input),
    }

    def node_frame():
        fuse(parts, [], cfg).message

    return {
        "fusion_core_ms": round(_median_ms(in_memory, repeat), 3),
        "fusion_frame_ms": round(_median_ms(node_frame, repeat), 3),
        "repetitions": repeat,
        "stixels_uon": 120, "stixels_fpht": 80, "grid_px": f"{W}x{H}",
    }


if __name__ == "__main__":
    print(bench_fusion())
