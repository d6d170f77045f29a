"""Pictures of a rendered frame for the README: left image, coloured labels, coloured disparity.

    python -m services.camera.pictures docs/images --seed 0 --index 3
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

# Cityscapes-like colours: background dark, free space the Cityscapes road purple
_LABEL_COLORS = {0: (30, 30, 30), 1: (128, 64, 128)}
_OBSTACLE_COLORS = [(255, 140, 0), (220, 20, 60), (255, 215, 0), (0, 200, 255), (50, 205, 50), (255, 0, 255),
                    (0, 128, 255), (255, 99, 71), (173, 255, 47)]


def label_colors(labels: np.ndarray) -> np.ndarray:
    """(H, W) uint8 label ids -> (H, W, 3) uint8 RGB."""
    out = np.zeros(labels.shape + (3,), np.uint8)
    for value in np.unique(labels):
        color = _LABEL_COLORS.get(int(value)) or _OBSTACLE_COLORS[(int(value) - 2) % len(_OBSTACLE_COLORS)]
        out[labels == value] = color
    return out


def disparity_colors(disparity: np.ndarray, max_px: float | None = None) -> np.ndarray:
    """(H, W) float px -> (H, W, 3) uint8 RGB, turbo colour map on sqrt(d), invalid black."""
    d = np.asarray(disparity, dtype=np.float32)
    top = max_px if max_px else (float(np.percentile(d[d > 0], 99.5)) if (d > 0).any() else 1.0)
    x = np.clip(np.sqrt(np.clip(d, 0, None) / top), 0, 1)
    rgb = cv2.cvtColor(cv2.applyColorMap((x * 255).astype(np.uint8), cv2.COLORMAP_TURBO), cv2.COLOR_BGR2RGB)
    rgb[d <= 0] = 0
    return rgb


def main(argv: list[str] | None = None) -> int:
    from services.camera.synth.render import render
    from services.camera.synth.scene import random_camera, random_scene
    from services.camera.synth_command import frame_seed

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--index", type=int, default=0)
    p.add_argument("--split", default="test")
    p.add_argument("--width", type=int, default=1024)
    args = p.parse_args(argv)
    fs = frame_seed(args.seed, args.split, args.index)
    cam = random_camera(np.random.default_rng([fs, 1]), args.width)
    r = render(random_scene(np.random.default_rng(fs), args.split), cam, seed=fs)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, img in (("synth_left.png", r.left), ("synth_labels.png", label_colors(r.labels)),
                      ("synth_disparity.png", disparity_colors(r.disparity))):
        cv2.imwrite(str(args.out / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    for o in r.objects:
        print(f"{o['shape']:9s} {o['distance_m']:6.1f} m  {o['height_m'] * 100:4.0f} cm  {o['pixels']:5d} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())
