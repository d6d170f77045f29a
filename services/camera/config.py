"""Camera service configuration."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from proto.streams import CAMERA_RATE_HZ


class EgoMask(BaseModel):
    """The own vehicle in this camera's image (e.g. the hood at the bottom): never an obstacle.

    Either a polygon in fractions of the image size (x right, y down, both 0..1), which fits any
    resolution of the camera, or a mask image (PNG, non-zero = own vehicle) at the camera's exact size.
    """

    model_config = ConfigDict(extra="forbid")

    polygon: list[tuple[float, float]] | None = Field(None, description="vertices (x/width, y/height), at least 3")
    image: str | None = Field(None, description="mask PNG at the camera's size; non-zero pixels are the own vehicle")

    @model_validator(mode="after")
    def _one(self) -> "EgoMask":
        if (self.polygon is None) == (self.image is None):
            raise ValueError("ego_mask needs exactly one of polygon or image")
        if self.polygon is not None:
            if len(self.polygon) < 3:
                raise ValueError(f"ego_mask polygon needs at least 3 vertices, got {len(self.polygon)}")
            if any(not (0.0 <= x <= 1.0 and 0.0 <= y <= 1.0) for x, y in self.polygon):
                raise ValueError("ego_mask polygon vertices are fractions of the image size, 0..1")
        return self


def ego_mask_array(mask: EgoMask, width: int, height: int) -> np.ndarray:
    """(height, width) bool: True on the own vehicle. A mask image must be exactly that size."""
    import cv2

    if mask.polygon is not None:
        out = np.zeros((height, width), np.uint8)
        pts = np.array([[x * width, y * height] for x, y in mask.polygon], np.float64)
        cv2.fillPoly(out, [np.round(pts * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
        return out > 0
    img = cv2.imread(mask.image, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"ego_mask image {mask.image} cannot be read")
    if img.shape != (height, width):
        raise ValueError(f"ego_mask image {mask.image} is {img.shape[1]}x{img.shape[0]}, "
                         f"the camera's images are {width}x{height}")
    return img > 0


class CameraConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    source: str = Field("synth", description="synth | laf:DIR[:split]")
    rate_hz: float = Field(CAMERA_RATE_HZ, gt=0.0, le=100.0, description="frames published per second")
    loop: bool = Field(True, description="start over at the end of the source")
    ground_truth: bool = Field(True, description="publish labels / instances / disparity on camera.truth when the "
                                                 "source has them and something subscribes to it")
    routes_wait_s: float = Field(1.0, ge=0.0, le=30.0,
                                 description="at start, wait up to this long for the bus to report subscribers of "
                                             "camera.stereo (and camera.truth with ground_truth on) before the "
                                             "first frame: a new session "
                                             "learns of existing subscribers shortly after it opens, and ground truth "
                                             "goes out only to a subscriber it knows of (a recording started before "
                                             "the camera lacked frame 0's truth)")
    right_grey: bool = Field(False, description="publish the right image grey (H, W) uint8, as the matchers read it, "
                                                "instead of colour (a third of the bytes); FPHT then tests grey "
                                                "only, without its chroma channels (fpht.chroma, counted in the "
                                                "fpht status as grey_only_frames)")
    frame_cache: bool = Field(True, description="decode each source frame once into raw arrays and serve memory maps "
                                                "of them (as a camera driver delivers raw frames), not PNG decoding")
    frame_cache_dir: str = Field("", description="where decoded frames are kept (default: <state dir>/frame-cache)")
    synth_frames: int = Field(24, ge=1, le=10000, description="synthetic frames rendered ahead into the cache")
    synth_seed: int = Field(777000, ge=0, description="seed of the live synthetic scenes (not a train/test seed)")
    synth_width: int = Field(1024, ge=64, le=4096)
    synth_height: int = Field(512, ge=32, le=2048)
    synth_workers: int = Field(1, ge=1, le=16, description="render processes filling the cache")
    cache_dir: str = Field("", description="where synthetic frames are cached (default: <state dir>/synth-cache)")
    ego_mask: EgoMask | None = Field(None, description="the own vehicle in this camera's image (never an obstacle); "
                                                       "sent with every frame (StereoFrame.ego_mask), so UON and "
                                                       "FPHT read it from there")

    @field_validator("source")
    @classmethod
    def _source(cls, v: str) -> str:
        if v != "synth" and not v.startswith("laf:"):
            raise ValueError("source must be 'synth' or 'laf:DIR[:split]'")
        if v.startswith("laf:") and not v[4:]:
            raise ValueError("laf: source needs a directory, e.g. laf:/data/lostandfound:test")
        return v
