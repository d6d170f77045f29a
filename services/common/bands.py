"""Image bands from the camera model: where obstacles are small, process at the camera's resolution.

A 10 cm obstacle at 50 m is about 4.5 px tall at 2048 px and 2 px at 1024 px, so the rows where the
road is far away need the input's own resolution, while the near rows do not. One definition of
those rows serves stereo, FPHT and UON alike (DESIGN §3).

* **far band**: from a margin above the flat-road horizon down to the row where the road is
  ``split_m`` away (plus ``pad_px``), processed at ``far_scale`` (1.0 = input pixels);
* **near band**: from the highest row a ``max_height_m`` obstacle standing at ``split_m`` reaches,
  down to the image bottom, processed at ``near_scale``.

The bands overlap so that every obstacle lies wholly inside the band that owns it; a detection
belongs to the band that contains its foot row (:meth:`Bands.owner`): far when its bottom row is
above ``split_row``, near otherwise. Rows are in input-image pixels, ``v1`` exclusive.

Example (the Lost and Found rig at 2048×1024):
    >>> from proto.messages import CameraModel
    >>> cam = CameraModel(2268.36, 2225.54, 1048.64, 519.28, 0.2221, 1.18, 0.05, 2048, 1024)
    >>> b = band_layout(cam)
    >>> (b.far.v0, b.far.v1, b.split_row, b.near.v0, b.near.v1)
    (375, 530, 514, 460, 1024)
    >>> round(float(road_depth_at_row(b.split_row, cam)), 1)  # the first near row
    24.8
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from proto.messages import CameraModel
from services.common.geometry import horizon_row, road_disparity, road_slant

# defaults of the band layout (the configs of stereo, FPHT and UON refer to these)
SPLIT_M = 25.0  # road distance where the far band ends
HORIZON_MARGIN_PX = 32  # rows above the flat-road horizon kept in the far band (pitch, crests), input px
PAD_PX = 16  # rows below the split row kept in the far band (patches straddling the split)
MAX_HEIGHT_M = 0.6  # tallest obstacle looked for
# the rows FPHT's tall-surface test reads above a stixel's foot, in multiples of the obstacle height
# (services.fpht.detector.on_tall_surface); stereo matches its near band from where the highest of
# them lies at the split distance, so that the test sees a car above a near stixel at its own disparity
TALL_TEST_SPAN = (1.1, 1.6)
TALL_TEST_TOP_M = TALL_TEST_SPAN[1] * MAX_HEIGHT_M
NEAR_SCALE = 0.5  # near band processing scale (input px → processing px)
FAR_SCALE = 1.0  # far band processing scale


@dataclass(frozen=True)
class Band:
    name: str
    v0: int  # first row, input pixels
    v1: int  # end row (exclusive), input pixels
    scale: float  # processing pixels per input pixel

    @property
    def rows(self) -> int:
        return self.v1 - self.v0

    def processing_shape(self, width: int) -> tuple[int, int]:
        """(rows, columns) of this band at its processing scale for an input ``width`` wide."""
        return max(1, int(round(self.rows * self.scale))), max(1, int(round(width * self.scale)))


@dataclass(frozen=True)
class Bands:
    far: Band
    near: Band
    split_row: int  # input row where the road is split_m away: feet above it belong to the far band

    def owner(self, v_bottom) -> np.ndarray:
        """True where a detection with this bottom row (input px) belongs to the far band."""
        return np.asarray(v_bottom) < self.split_row

    def __iter__(self):
        return iter((self.far, self.near))


def road_row(distance_m: float, cam: CameraModel) -> float:
    """Image row (input px) of the flat road ``distance_m`` ahead."""
    # the flat road's disparity is zero at the horizon and grows by road_slant per row
    return horizon_row(cam) + cam.fx * cam.baseline_m / distance_m / road_slant(cam)


def road_depth_at_row(v, cam: CameraModel):
    """Flat-road distance (m) seen at input row ``v``; inf at or above the horizon."""
    d = np.asarray(road_disparity(v, cam), np.float64)
    with np.errstate(divide="ignore"):
        return np.where(d > 0, cam.fx * cam.baseline_m / np.maximum(d, 1e-12), np.inf)


def band_layout(cam: CameraModel, split_m: float = SPLIT_M, *, horizon_margin_px: int = HORIZON_MARGIN_PX,
                pad_px: int = PAD_PX, max_height_m: float = MAX_HEIGHT_M, far_scale: float = FAR_SCALE,
                near_scale: float = NEAR_SCALE) -> Bands:
    """The far and near bands of an input image seen by ``cam`` (at the input's size)."""
    if split_m <= 0 or max_height_m <= 0:
        raise ValueError(f"split_m and max_height_m must be positive, got {split_m}, {max_height_m}")
    if not (0 < far_scale <= 1 and 0 < near_scale <= 1):
        raise ValueError(f"band scales must lie in (0, 1], got far {far_scale}, near {near_scale}")
    h = int(cam.height)
    v_h = horizon_row(cam)
    split = int(np.clip(math.ceil(road_row(split_m, cam)), 0, h))
    far_v0 = int(np.clip(math.floor(v_h - horizon_margin_px), 0, h))
    far_v1 = int(np.clip(split + pad_px, far_v0 + 1, h))
    reach = int(math.ceil(cam.fy * max_height_m / split_m))  # rows a tall obstacle at split_m spans
    near_v0 = int(np.clip(split - reach, 0, h - 1))
    return Bands(far=Band("far", far_v0, far_v1, far_scale), near=Band("near", near_v0, h, near_scale),
                 split_row=split)


__all__ = ["Band", "Bands", "band_layout", "road_depth_at_row", "road_row", "FAR_SCALE", "HORIZON_MARGIN_PX",
           "MAX_HEIGHT_M", "NEAR_SCALE", "PAD_PX", "SPLIT_M", "TALL_TEST_SPAN", "TALL_TEST_TOP_M"]


def crop_camera(camera: CameraModel, v0: int, v1: int) -> CameraModel:
    """The rig seen through image rows v0 … v1 − 1 (the principal point moves up by v0)."""
    return dataclasses.replace(camera, v0=camera.v0 - v0, height=v1 - v0)
