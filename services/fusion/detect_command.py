"""`lostcargo detect`: the whole pipeline in-process on one stereo pair.

Writes det.json (Fusion-Prob stixels above threshold, every method's stixels, stage timings; all
coordinates in the input image's pixels) and optionally an overlay in the style of the paper's
Fig. 1 (stixels coloured by distance, red near to green far).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np

# the fields of one stixel in det.json, in this order
DET_FIELDS = ("u", "width", "v_top", "v_bottom", "disparity", "distance_m", "height_m", "confidence",
              "p_uon", "p_fpht", "p_disp")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--left", required=True, help="left image (PNG, 8 or 16 bit)")
    parser.add_argument("--right", required=True, help="right image, same size")
    parser.add_argument("--camera", required=True, help="Cityscapes / Lost and Found camera.json")
    parser.add_argument("--out", default=None, help="det.json path (default: print to stdout)")
    parser.add_argument("--overlay", default=None, help="PNG with the Fusion-Prob stixels drawn over the left image")
    parser.add_argument("--model", default=None, help="UON ONNX model (default: the UON config's model_path)")
    parser.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    parser.add_argument("--width", type=int, default=None,
                        help="processing width of SGM, UON and FPHT, px (default: the services' configs, 1024)")
    parser.add_argument("--p-thresh", type=float, default=None, help="Fusion-Prob threshold (default: the fusion config's p_thresh)")


def read_image(path: str) -> np.ndarray:
    """PNG → (H, W, 3) RGB (or (H, W) grey), uint8 or uint16, as stored."""
    import cv2

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SystemExit(f"cannot read image {path}")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3:
        img = np.ascontiguousarray(img[..., ::-1])
    return img


def read_camera(path: str, width: int, height: int):
    from proto import ProtoError
    from proto.messages import CameraModel

    try:
        doc = json.loads(pathlib.Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"cannot read camera file {path}: {exc}") from None
    try:
        return CameraModel.from_cityscapes(doc, width, height)
    except ProtoError as exc:
        raise SystemExit(f"{path}: {exc}") from None


def stixel_rows(cols: dict) -> list[dict]:
    """Columns → the det.json objects (non-finite numbers become null)."""
    from proto.messages import CHANNEL_NAMES

    rows = []
    for i in range(len(cols["u"])):
        row = {}
        for k in DET_FIELDS:
            v = cols[k][i]
            if k in ("u", "width", "v_top", "v_bottom"):
                row[k] = int(v)
            else:
                f = float(v)
                row[k] = f if math.isfinite(f) else None
        bits = int(cols["channels"][i])
        row["channels"] = [name for bit, name in CHANNEL_NAMES.items() if bits & bit]
        rows.append(row)
    return rows


def detection_document(result) -> dict:
    methods = result.methods
    return {
        "stixels": stixel_rows(methods["fusion-prob"]),
        "methods": {name: stixel_rows(cols) for name, cols in methods.items()},
        "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()},
    }


def run(args: argparse.Namespace) -> int:
    from services.fusion.config import FusionConfig
    from services.fusion.overlay import draw_stixels
    from services.fusion.pipeline import Pipeline

    left, right = read_image(args.left), read_image(args.right)
    if left.shape != right.shape:
        raise SystemExit(f"left {left.shape} and right {right.shape} differ in size")
    camera = read_camera(args.camera, left.shape[1], left.shape[0])
    fusion = FusionConfig() if args.p_thresh is None else FusionConfig(p_thresh=args.p_thresh)
    try:
        pipe = Pipeline.build(args.model, fusion_cfg=fusion, threads=args.threads, processing_width=args.width)
    except (ValueError, OSError) as exc:  # a missing or broken model names itself
        raise SystemExit(f"lostcargo detect: {exc}") from None
    result = pipe.run(left, right, camera)
    doc = detection_document(result)
    text = json.dumps(doc, indent=1, allow_nan=False)
    if args.out:
        pathlib.Path(args.out).write_text(text + "\n")
    else:
        sys.stdout.write(text + "\n")
    if args.overlay:
        import cv2

        img = draw_stixels(left, result.methods["fusion-prob"])
        if not cv2.imwrite(args.overlay, np.ascontiguousarray(img[..., ::-1])):
            raise SystemExit(f"cannot write {args.overlay}")
    n = len(doc["stixels"])
    print(f"{n} Fusion-Prob stixels, {result.timings_ms['total']:.0f} ms", file=sys.stderr)
    return 0
