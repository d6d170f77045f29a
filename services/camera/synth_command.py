"""`lostcargo synth`: render random stereo scenes into a Lost and Found layout folder.

Seeds: frame ``i`` of ``--split`` with ``--seed S`` draws its scene from
``numpy.random.default_rng(frame_seed(S, split, i))`` = ``2·(S·10⁶ + i) + (0 train | 1 test)``, so train and
test never share a seed (for fewer than 10⁶ frames per seed). Frames are grouped into scenes of
``--frames-per-scene`` that share one jittered camera rig (seeded by the scene's first frame).
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

log = logging.getLogger("lostcargo.synth")

SPLITS = ("train", "test")


def frame_seed(seed: int, split: str, index: int) -> int:
    if split not in SPLITS:
        raise ValueError(f"split must be train or test, got {split!r}")
    if not 0 <= index < 1_000_000:
        raise ValueError(f"frame index must be in [0, 10^6), got {index}")
    return 2 * (seed * 1_000_000 + index) + SPLITS.index(split)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="root folder of the Lost and Found layout")
    parser.add_argument("--split", choices=SPLITS, default="train")
    parser.add_argument("--frames", type=int, default=10, help="number of frames to render")
    parser.add_argument("--start", type=int, default=0, help="index of the first frame (to extend a folder)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--width", type=int, default=1024)
    parser.add_argument("--height", type=int, default=None, help="default: width/2 (the rig's aspect ratio)")
    parser.add_argument("--workers", type=int, default=2, help="render processes")
    parser.add_argument("--supersample", type=int, default=1, help="s×s rays per pixel for the images")
    parser.add_argument("--noise", type=float, default=1.5, help="sensor noise std (DN)")
    parser.add_argument("--frames-per-scene", type=int, default=20, help="frames sharing one camera rig")
    parser.add_argument("--overwrite", action="store_true", help="re-render frames already present")
    parser.add_argument("--style", default="A", help="render style family (services/camera/synth/styles.py): "
                        "A = training style; B = held-out style, test split only, never trained on")


def frame_ref(seed: int, index: int, per_scene: int, style: str = "A"):
    from services.camera.laf import FrameRef
    from services.camera.synth.styles import scene_prefix

    k = index // per_scene
    return FrameRef(scene=f"{scene_prefix(style)}_s{seed}_{k:03d}", seq=k, frame=index)


def render_one(out: str, split: str, seed: int, index: int, width: int, height: int | None, supersample: int,
               noise: float, per_scene: int, overwrite: bool, style: str = "A") -> tuple[int, int, float]:
    """Render and write frame ``index``; returns (index, objects written, seconds) (-1 objects: skipped)."""
    import numpy as np

    from services.camera.laf import frame_paths, write_frame
    from services.camera.synth.render import render
    from services.camera.synth.scene import random_camera, random_scene

    ref = frame_ref(seed, index, per_scene, style)
    if not overwrite and frame_paths(out, split, ref)["objects"].exists():
        return index, -1, 0.0
    t0 = time.perf_counter()
    first = (index // per_scene) * per_scene
    cam = random_camera(np.random.default_rng([frame_seed(seed, split, first), 1]), width, height)
    fs = frame_seed(seed, split, index)
    spec = random_scene(np.random.default_rng(fs), split, style)
    r = render(spec, cam, noise_sigma=noise, supersample=supersample, seed=fs)
    write_frame(out, split, ref, left=r.left, right=r.right, camera=cam, disparity=r.disparity, labels=r.labels,
                instances=r.instances, objects=r.objects)
    return index, len(r.objects), time.perf_counter() - t0


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.frames < 0 or args.start < 0 or args.workers < 1 or args.width < 16 or args.frames_per_scene < 1:
        raise SystemExit("lostcargo synth: --frames/--start >= 0, --workers >= 1, --width >= 16, --frames-per-scene >= 1")
    from services.camera.synth.styles import TRAIN_STYLES, STYLES

    if args.style not in STYLES:
        raise SystemExit(f"lostcargo synth: unknown --style {args.style!r}; known: {sorted(STYLES)}")
    if args.split == "train" and args.style not in TRAIN_STYLES:
        raise SystemExit(f"lostcargo synth: style {args.style} is held out for testing; use --split test")
    out = str(args.out)
    os.makedirs(out, exist_ok=True)
    jobs = [(out, args.split, args.seed, i, args.width, args.height, args.supersample, args.noise,
             args.frames_per_scene, args.overwrite, args.style) for i in range(args.start, args.start + args.frames)]
    times, objects, skipped = [], 0, 0
    bar = tqdm(total=len(jobs), desc=f"synth {args.split}", unit="frame")
    if args.workers == 1:
        results = (render_one(*j) for j in jobs)
        for res in results:
            skipped, objects = _tally(res, times, objects, skipped, bar)
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = [pool.submit(render_one, *j) for j in jobs]
            for fut in as_completed(futures):
                skipped, objects = _tally(fut.result(), times, objects, skipped, bar)
    bar.close()
    if times:
        times.sort()
        log.info("rendered %d frames (%d skipped, %d obstacles), median %.2f s/frame per worker",
                 len(times), skipped, objects, times[len(times) // 2])
    else:
        log.info("nothing to render (%d frames already present)", skipped)
    return 0


def _tally(res, times, objects, skipped, bar):
    _, n, dt = res
    if n < 0:
        skipped += 1
    else:
        times.append(dt)
        objects += n
    bar.update(1)
    return skipped, objects
