"""`lostcargo heatmap`: UON's p(obstacle) of one left image, float32 (H, W) on the image's grid.

The same code the ``uon`` service runs (:class:`services.uon.step.UonStep`, whatever view and
bands its config names, calibration and ego mask included), without a right camera:

    lostcargo heatmap --left frame.png [--camera cam.json] --out p.npy [--set view="bands"]

Without ``--camera`` the Lost and Found rig scaled to the image's width is assumed (the bands
view needs the camera's horizon; the full view does not depend on it).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--left", required=True, type=Path, help="left image (PNG/JPEG, 8 or 16 bit)")
    parser.add_argument("--camera", type=Path, default=None, help="camera.json (Cityscapes / Lost and Found format)")
    parser.add_argument("--out", required=True, type=Path, help=".npy file for p(obstacle), float32 (H, W)")
    parser.add_argument("--model", default=None, help="UON ONNX model (default: the uon config's model_path)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=JSON",
                        help="uon config override, e.g. --set view='\"bands\"' (repeatable)")


def _config(items: list[str], model: str | None):
    from services.uon.config import UonConfig

    over = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep:
            raise SystemExit(f"lostcargo heatmap: --set wants FIELD=JSON, got {item!r}")
        try:
            over[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            over[key.strip()] = raw
    if model:
        over["model_path"] = model
    try:
        return UonConfig(**over)
    except ValueError as exc:
        raise SystemExit(f"lostcargo heatmap: {exc}") from None


def _camera(path: Path | None, width: int, height: int):
    from services.camera.laf import _camera_from_json  # the dataset's own camera.json reader
    from services.camera.synth.scene import fit_height
    from services.common.geometry import LAF_CAMERA_2048

    if path is None:
        return fit_height(LAF_CAMERA_2048.scaled(width), height)
    try:
        return _camera_from_json(path, width, height)
    except ValueError as exc:
        raise SystemExit(f"lostcargo heatmap: {exc}") from None


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from proto import messages as m
    from services.fusion.detect_command import read_image
    from services.uon.inference import ModelLoadError
    from services.uon.labels import OBSTACLE
    from services.uon.step import UonStep

    img = read_image(str(args.left))  # the same reader as `lostcargo detect`: RGB (or grey), 8 or 16 bit
    h, w = img.shape[:2]
    cfg = _config(args.set, args.model)
    camera = _camera(args.camera, w, h)
    try:
        step = UonStep(cfg)
    except ModelLoadError as exc:
        raise SystemExit(f"lostcargo heatmap: {exc}") from None
    frame = m.StereoFrame(header=m.Header("heatmap", 0, 0), camera=camera, left=img, right=img)
    try:
        heat = step.heatmap(frame)
    except ValueError as exc:
        raise SystemExit(f"lostcargo heatmap: {exc}") from None
    p = heat.probs[OBSTACLE]
    if p.shape != (h, w):
        p = cv2.resize(p, (w, h), interpolation=cv2.INTER_LINEAR)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.save(args.out, p.astype(np.float32))
    print(json.dumps({"out": str(args.out), "shape": [h, w], "view": cfg.view, "max": float(p.max()),
                      "compute_ms": round(heat.message.compute_ms, 1)}), file=sys.stdout)
    return 0
