"""The live view's picture: the left camera image of a stereo frame as a JPEG."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from proto import messages as m
from proto.schema import decode


def to_display(image: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, 3) RGB, uint8 or uint16 → uint8 BGR (OpenCV's order) for encoding."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    if image.ndim == 2:
        return np.ascontiguousarray(image)
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)


def encode_jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    ok, buf = cv2.imencode(".jpg", to_display(image), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"OpenCV could not encode an image of shape {image.shape} as JPEG")
    return buf.tobytes()


@functools.lru_cache(maxsize=4)
def left_jpeg(payload: bytes, quality: int = 80) -> tuple[int, int, int, bytes]:
    """(frame_id, width, height, JPEG) of a ``camera.stereo`` payload; cached, the page polls it."""
    frame = decode(payload, m.StereoFrame)
    h, w = frame.left.shape[:2]
    return frame.header.frame_id, w, h, encode_jpeg(frame.left, quality)
