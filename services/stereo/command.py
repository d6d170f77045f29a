"""`lostcargo disparity`: SGM disparity of one stereo pair, written in the Lost and Found encoding."""

from __future__ import annotations

import argparse
import json
import logging
import pathlib

log = logging.getLogger("lostcargo.disparity")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--left", required=True, help="left image (PNG, 8 or 16 bit)")
    parser.add_argument("--right", required=True, help="right image")
    parser.add_argument("--camera", required=True, help="Cityscapes / Lost and Found camera.json")
    parser.add_argument("--out", required=True, help="output disparity PNG (uint16, p = d·256 + 1, 0 invalid)")
    parser.add_argument("--config", default=None, metavar="FILE", help="stereo config as JSON")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=JSON",
                        help="override one stereo config field, e.g. --set num_disparities=128")
    parser.add_argument("--processing-resolution", action="store_true",
                        help="write at processing resolution instead of the input's (disparities in its px)")


def _config(args: argparse.Namespace):
    from services.common.service_command import load_config
    from services.stereo.config import StereoConfig

    try:
        return StereoConfig.model_validate(load_config(args))
    except Exception as exc:  # pydantic's message names the field
        raise SystemExit(f"bad stereo config: {exc}") from None


def _read(path: str, what: str):
    import cv2

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SystemExit(f"cannot read {what} image {path}")
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2RGB)
    return img


def run(args: argparse.Namespace) -> int:
    import time

    import cv2

    from proto.messages import CameraModel
    from services.stereo.encoding import encode_laf, to_input_resolution
    from services.stereo.sgm import compute_disparity

    cfg = _config(args)
    left, right = _read(args.left, "left"), _read(args.right, "right")
    try:
        doc = json.loads(pathlib.Path(args.camera).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"cannot read camera file {args.camera}: {exc}") from None
    camera = CameraModel.from_cityscapes(doc, width=left.shape[1], height=left.shape[0])
    t0 = time.perf_counter()
    try:
        disp, cam = compute_disparity(left, right, camera, cfg)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    ms = (time.perf_counter() - t0) * 1e3
    if not args.processing_resolution:
        disp = to_input_resolution(disp, camera.width, camera.height)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), encode_laf(disp)):
        raise SystemExit(f"cannot write {out}")
    valid = float((disp > 0).mean())
    log.info("wrote %s (%dx%d, %.1f%% valid, SGM at %d px in %.0f ms)", out, disp.shape[1], disp.shape[0],
             100 * valid, cam.width, ms)
    return 0
