"""Foxglove views of our messages, as JSON: the left image and stixels drawn as boxes.

Pure functions from decoded messages to ``foxglove.CompressedImage`` / ``foxglove.ImageAnnotations``
JSON bodies (field names per the Foxglove schema reference), and the JSON schemas we register for
them. Annotations carry the image's capture stamp so the Image panel pairs them with their frame.
"""

from __future__ import annotations

import base64
import json
from typing import Any

import cv2
import numpy as np

from proto import messages as m
from proto import streams
from proto.schema import decode
from services.gateway.imaging import to_display

IMAGE_SCHEMA = "foxglove.CompressedImage"
ANNOTATIONS_SCHEMA = "foxglove.ImageAnnotations"
IMAGE_FORMATS = ("jpeg", "png")
CAMERA_FRAME = "left_camera"
LINE_LOOP = 2  # PointsAnnotationType: 0 unknown, 1 points, 2 line loop, 3 line strip, 4 line list

# box colour per stixel producer (RGBA in 0..1), so several annotation topics can be shown at once
COLOURS = {"uon": (0.20, 0.60, 1.00, 1.0), "fpht": (1.00, 0.60, 0.10, 1.0), "fusion": (1.00, 0.15, 0.15, 1.0)}
_DEFAULT_COLOUR = (0.9, 0.9, 0.2, 1.0)

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_POINT2 = {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}
IMAGE_JSONSCHEMA = {
    "title": IMAGE_SCHEMA, "type": "object",
    "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                   "data": {"type": "string", "contentEncoding": "base64"}, "format": {"type": "string"}},
}
_POINTS_ANNOTATION = {
    "type": "object",
    "properties": {"timestamp": _TIME, "type": {"type": "integer", "minimum": 0, "maximum": 4},
                   "points": {"type": "array", "items": _POINT2}, "outline_color": _COLOR,
                   "outline_colors": {"type": "array", "items": _COLOR}, "fill_color": _COLOR,
                   "thickness": {"type": "number"}},
}
ANNOTATIONS_JSONSCHEMA = {
    "title": ANNOTATIONS_SCHEMA, "type": "object",
    "properties": {"circles": {"type": "array", "items": {"type": "object"}},
                   "points": {"type": "array", "items": _POINTS_ANNOTATION},
                   "texts": {"type": "array", "items": {"type": "object"}}},
}


def stamp(ns: int) -> dict[str, int]:
    """Nanoseconds since the epoch → Foxglove's ``{sec, nsec}``."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def encode_image(image: np.ndarray, fmt: str = "jpeg", quality: int = 80) -> bytes:
    """An RGB (or grey) wire image as JPEG or PNG bytes."""
    if fmt not in IMAGE_FORMATS:
        raise ValueError(f"image format {fmt!r}: choose from {', '.join(IMAGE_FORMATS)}")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", to_display(image), params)
    if not ok:
        raise ValueError(f"OpenCV could not encode an image of shape {image.shape} as {fmt}")
    return buf.tobytes()


def compressed_image(frame: m.StereoFrame, fmt: str = "jpeg", quality: int = 80) -> dict[str, Any]:
    """``foxglove.CompressedImage`` of the left image of a stereo frame."""
    return {"timestamp": stamp(frame.header.stamp_ns), "frame_id": CAMERA_FRAME,
            "data": base64.b64encode(encode_image(frame.left, fmt, quality)).decode("ascii"), "format": fmt}


def _rgba(colour: tuple[float, ...]) -> dict[str, float]:
    return dict(zip("rgba", colour))


def stixel_annotations(frame: m.StixelFrame) -> dict[str, Any]:
    """``foxglove.ImageAnnotations``: one closed box per stixel, in input-image pixels.

    Foxglove's pixel coordinates start at the top-left corner of the top-left pixel, so a stixel
    covering columns ``u … u+width-1`` and rows ``v_top … v_bottom`` spans ``[u, u+width]`` ×
    ``[v_top, v_bottom+1]``.
    """
    colour = COLOURS.get(frame.producer, _DEFAULT_COLOUR)
    line, fill = _rgba(colour), _rgba((*colour[:3], 0.25))
    ts = stamp(frame.header.stamp_ns)
    boxes = []
    for u, w, top, bottom in zip(frame.u.tolist(), frame.width.tolist(), frame.v_top.tolist(), frame.v_bottom.tolist()):
        x0, x1, y0, y1 = float(u), float(u + w), float(top), float(bottom + 1)
        boxes.append({"timestamp": ts, "type": LINE_LOOP, "thickness": 2.0, "outline_color": line,
                      "outline_colors": [], "fill_color": fill,
                      "points": [{"x": x0, "y": y0}, {"x": x1, "y": y0}, {"x": x1, "y": y1}, {"x": x0, "y": y1}]})
    return {"circles": [], "points": boxes, "texts": []}


def to_json(body: dict[str, Any]) -> bytes:
    return json.dumps(body, separators=(",", ":")).encode()


SCHEMAS = {IMAGE_SCHEMA: IMAGE_JSONSCHEMA, ANNOTATIONS_SCHEMA: ANNOTATIONS_JSONSCHEMA}


def schema_of(stream_name: str) -> str | None:
    """The Foxglove schema a stream is shown with, ``None`` when it has no Foxglove view."""
    cls = streams.stream(stream_name).message
    return IMAGE_SCHEMA if cls is m.StereoFrame else ANNOTATIONS_SCHEMA if cls is m.StixelFrame else None


def view(stream_name: str, payload: bytes, image_format: str = "jpeg") -> dict[str, Any] | None:
    """The Foxglove JSON body of one payload of ``stream_name`` (raises ProtoError on a bad payload)."""
    schema = schema_of(stream_name)
    if schema == IMAGE_SCHEMA:
        return compressed_image(decode(payload, m.StereoFrame), image_format)
    if schema == ANNOTATIONS_SCHEMA:
        return stixel_annotations(decode(payload, m.StixelFrame))
    return None
