"""Every message type on the bus.

Units are SI unless the name says otherwise (``_px``, ``_ms``, ``_ns``). Images are in the input
image's pixels; ``Disparity`` is at processing resolution and says its scale.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from proto.errors import ProtoError
from proto.schema import array, message

# The three UON classes, in heat-map channel order.
UON_CLASSES = ("free_space", "obstacle", "background")

# Channel bits of a stixel: which detectors produced it.
CHANNEL_UON = 1
CHANNEL_FPHT = 2
CHANNEL_STIXELS = 4
CHANNEL_NAMES = {CHANNEL_UON: "uon", CHANNEL_FPHT: "fpht", CHANNEL_STIXELS: "stixels"}


@message("camera")
class CameraModel:
    """Rectified stereo rig, Lost and Found / Cityscapes conventions (pitch > 0 looks down)."""

    fx: float
    fy: float
    u0: float
    v0: float
    baseline_m: float
    height_m: float
    pitch_rad: float
    width: int
    height: int
    roll_rad: float = 0.0
    yaw_rad: float = 0.0

    def check(self) -> None:
        if self.fx <= 0 or self.fy <= 0 or self.baseline_m <= 0 or self.width <= 0 or self.height <= 0:
            raise ProtoError("value", f"camera has non-positive fx/fy/baseline/size: {self}")

    def scaled(self, width: int) -> "CameraModel":
        """The same rig seen at another image width (the aspect ratio is kept)."""
        s = width / self.width
        return dataclasses.replace(
            self, fx=self.fx * s, fy=self.fy * s, u0=self.u0 * s, v0=self.v0 * s,
            width=width, height=int(round(self.height * s)),
        )

    @classmethod
    def from_cityscapes(cls, doc: dict[str, Any], width: int, height: int) -> "CameraModel":
        """Parse a Cityscapes / Lost and Found ``camera.json`` document."""
        try:
            ext, intr = doc["extrinsic"], doc["intrinsic"]
            cam = cls(
                fx=float(intr["fx"]), fy=float(intr["fy"]), u0=float(intr["u0"]), v0=float(intr["v0"]),
                baseline_m=float(ext["baseline"]), height_m=float(ext["z"]), pitch_rad=float(ext["pitch"]),
                roll_rad=float(ext.get("roll", 0.0)), yaw_rad=float(ext.get("yaw", 0.0)),
                width=int(width), height=int(height),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ProtoError("missing_field", f"camera.json lacks or mangles {exc}") from None
        cam.check()
        return cam

    def to_cityscapes(self) -> dict[str, Any]:
        return {
            "extrinsic": {"baseline": self.baseline_m, "pitch": self.pitch_rad, "roll": self.roll_rad,
                          "yaw": self.yaw_rad, "x": 1.7, "y": 0.1, "z": self.height_m},
            "intrinsic": {"fx": self.fx, "fy": self.fy, "u0": self.u0, "v0": self.v0},
        }


@message("header")
class Header:
    """Identity of the frame a message derives from; copied unchanged downstream."""

    source: str
    frame_id: int
    stamp_ns: int  # capture time, time.time_ns() of the camera process
    valid: bool = True


@message("camera_truth")
class CameraTruth:
    """Ground truth of one camera frame (``camera.truth``): only recorders and evaluations need it,
    so it travels apart from the pixels the detectors read; joined to its frame by ``header``."""

    header: Header
    labels: np.ndarray = array(("uint8",), (2,))  # 0 background, 1 free space, >= 2 obstacle class
    instances: np.ndarray = array(("int32",), (2,))  # class * 1000 + index, 0 none
    disparity: np.ndarray | None = array(("float32",), (2,), finite=True, default=None)  # px, 0 = invalid

    def check(self) -> None:
        shape = self.labels.shape
        for name in ("instances", "disparity"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != shape:
                raise ProtoError("shape", f"camera_truth.{name} {arr.shape} != labels {shape}")


@message("frame_info")
class FrameInfo:
    """That a camera frame exists (``camera.frame``): its header and rig, no pixels. What a
    subscriber that only needs to know which frames to expect listens to."""

    header: Header
    camera: CameraModel


EGO_CELL_PX = 8  # the ego mask travels with each frame at 1/8 of the image's size (32 kB at 2048×1024)


def ego_cells_shape(width: int, height: int) -> tuple[int, int]:
    """(rows, columns) of the ego-mask cell grid of a ``width`` × ``height`` image."""
    return -(-height // EGO_CELL_PX), -(-width // EGO_CELL_PX)


@message("stereo_frame")
class StereoFrame:
    """A rectified pair. ``right`` may be grey (H, W): the matchers read it grey only (the camera's
    ``right_grey`` option publishes it so, converted as services.stereo.sgm.to_grey converts)."""

    header: Header
    camera: CameraModel
    left: np.ndarray = array(("uint8", "uint16"), (2, 3))
    right: np.ndarray = array(("uint8", "uint16"), (2, 3))
    # the own vehicle (the camera's ego_mask): non-zero cells of EGO_CELL_PX × EGO_CELL_PX image
    # pixels holding any of it, (ceil(H / EGO_CELL_PX), ceil(W / EGO_CELL_PX)); None = no mask
    ego_mask: np.ndarray | None = array(("uint8",), (2,), default=None)

    def check(self) -> None:
        if self.ego_mask is not None and self.ego_mask.shape != ego_cells_shape(self.camera.width,
                                                                                 self.camera.height):
            raise ProtoError("shape", f"stereo_frame.ego_mask {self.ego_mask.shape} != "
                                      f"{ego_cells_shape(self.camera.width, self.camera.height)} cells of "
                                      f"{EGO_CELL_PX} px for a {self.camera.width}x{self.camera.height} image")
        if self.left.shape[:2] != self.right.shape[:2]:
            raise ProtoError("shape", f"stereo_frame.left {self.left.shape} != right {self.right.shape} (rows, columns)")
        for name in ("left", "right"):
            img = getattr(self, name)
            if img.ndim == 3 and img.shape[2] != 3:
                raise ProtoError("shape", f"stereo_frame.{name} has {img.shape[2]} channels, expected 3 (or grey)")
        if self.left.shape[:2] != (self.camera.height, self.camera.width):
            raise ProtoError("shape", f"stereo_frame.left {self.left.shape[:2]} != camera size "
                                      f"{(self.camera.height, self.camera.width)}")


@message("disparity")
class Disparity:
    """SGM disparity at processing resolution, and optionally the far band at input resolution.

    ``far_disparity`` (services.common.bands): the input-image rows far_row0 … far_row0 + rows − 1,
    all ``input_width`` columns, in input pixels; absent (None) when SGM ran on one grid only.
    """

    header: Header
    camera: CameraModel  # at processing resolution
    disparity: np.ndarray = array(("float16", "float32"), (2,))  # px at processing resolution, 0 = invalid
    input_width: int = 0  # width of the camera image the disparity was computed from
    compute_ms: float = 0.0
    far_disparity: np.ndarray | None = array(("float16", "float32"), (2,), default=None)  # input px, 0 = invalid
    far_row0: int = 0  # input-image row of far_disparity[0]

    def check(self) -> None:
        if self.far_disparity is None:
            return
        if self.input_width <= 0 or self.far_disparity.shape[1] != self.input_width:
            raise ProtoError("shape", f"disparity.far_disparity is {self.far_disparity.shape[1]} wide, "
                                      f"input_width is {self.input_width}")
        input_height = round(self.camera.height * self.input_width / self.camera.width)
        if self.far_row0 < 0 or self.far_row0 + self.far_disparity.shape[0] > input_height:
            raise ProtoError("shape", f"disparity.far_disparity rows {self.far_row0} … "
                                      f"{self.far_row0 + self.far_disparity.shape[0]} leave the input's "
                                      f"{input_height} rows")


@message("heatmap")
class HeatMap:
    header: Header
    probs: np.ndarray = array(("uint8",), (3,))  # (3, H, W), p * 255, channels UON_CLASSES
    input_width: int = 0
    compute_ms: float = 0.0


STIXEL_INT_FIELDS = ("u", "width", "v_top", "v_bottom", "n_points", "channels", "tentative")
STIXEL_FLOAT_FIELDS = ("disparity", "distance_m", "height_m", "confidence", "llr", "p_uon", "p_fpht", "p_disp")


@message("stixels")
class StixelFrame:
    """Stixels as struct-of-arrays, one entry per stixel, in the input image's pixels."""

    header: Header
    producer: str
    stixel_width: int
    u: np.ndarray = array(("int32",), (1,))
    width: np.ndarray = array(("int32",), (1,))
    v_top: np.ndarray = array(("int32",), (1,))
    v_bottom: np.ndarray = array(("int32",), (1,))
    disparity: np.ndarray = array(("float32",), (1,))
    distance_m: np.ndarray = array(("float32",), (1,), finite=False)  # inf where disparity is 0
    height_m: np.ndarray = array(("float32",), (1,))
    confidence: np.ndarray = array(("float32",), (1,))
    n_points: np.ndarray = array(("int32",), (1,))
    llr: np.ndarray = array(("float32",), (1,))  # mean log likelihood ratio (FPHT), 0 elsewhere
    p_uon: np.ndarray = array(("float32",), (1,))
    p_fpht: np.ndarray = array(("float32",), (1,))
    p_disp: np.ndarray = array(("float32",), (1,))
    channels: np.ndarray = array(("int32",), (1,))  # CHANNEL_* bits
    # 1: an FPHT stixel below FPHT's own rules (weaker evidence), which only the fusion may report
    # where UON sees an obstacle too (FusionConfig.tentative_min_p_obstacle); in the fused output a
    # stixel the fusion took from that tier. 0 everywhere else
    # (absent in recordings made before it: read as all 0)
    tentative: np.ndarray | None = array(("int32",), (1,), default=None)
    method: str = ""
    degraded: bool = False
    missing: list[str] = dataclasses.field(default_factory=list)
    compute_ms: float = 0.0

    def check(self) -> None:
        n = len(self.u)
        if self.tentative is None:
            self.tentative = np.zeros(n, np.int32)
        for name in STIXEL_INT_FIELDS + STIXEL_FLOAT_FIELDS:
            if len(getattr(self, name)) != n:
                raise ProtoError("shape", f"stixels.{name} has {len(getattr(self, name))} entries, stixels.u has {n}")

    def __len__(self) -> int:
        return len(self.u)

    @classmethod
    def empty(cls, header: Header, producer: str, stixel_width: int, **kw: Any) -> "StixelFrame":
        return cls.from_columns(header, producer, stixel_width, {}, **kw)

    @classmethod
    def from_columns(cls, header: Header, producer: str, stixel_width: int,
                     columns: dict[str, Any], **kw: Any) -> "StixelFrame":
        """Build from a dict of per-field sequences; absent fields are zeros."""
        n = len(next(iter(columns.values()))) if columns else 0
        arrays: dict[str, np.ndarray] = {}
        for name in STIXEL_INT_FIELDS:
            arrays[name] = np.asarray(columns.get(name, np.zeros(n)), dtype=np.int32).reshape(n)
        for name in STIXEL_FLOAT_FIELDS:
            arrays[name] = np.asarray(columns.get(name, np.zeros(n)), dtype=np.float32).reshape(n)
        unknown = set(columns) - set(arrays)
        if unknown:
            raise ValueError(f"unknown stixel fields {sorted(unknown)}")
        frame = cls(header=header, producer=producer, stixel_width=stixel_width, **arrays, **kw)
        frame.check()
        return frame

    def rows(self) -> list[dict[str, Any]]:
        """One dict per stixel (for JSON outputs)."""
        out = []
        for i in range(len(self)):
            row: dict[str, Any] = {n: int(getattr(self, n)[i]) for n in STIXEL_INT_FIELDS}
            row.update({n: float(getattr(self, n)[i]) for n in STIXEL_FLOAT_FIELDS})
            row["channels"] = [name for bit, name in CHANNEL_NAMES.items() if int(self.channels[i]) & bit]
            out.append(row)
        return out


@message("frame_dropped")
class FrameDropped:
    header: Header
    stage: str
    reason: str


@message("status")
class Status:
    service: str
    instance: str
    host: str
    pid: int
    version: str
    state: str  # starting | running | degraded | stopping
    stamp_ns: int
    started_ns: int
    frames_in: int
    frames_out: int
    frames_dropped: int  # skipped by newest-wins queues plus frames given up
    errors: dict[str, int]
    latency_p50_ms: float
    latency_p95_ms: float
    fps: float
    config_revision: int
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)


@message("config_update")
class ConfigUpdate:
    service: str
    revision: int
    config: dict[str, Any]  # the whole config, already merged and validated by the sender
    request_id: str = ""


@message("config_ack")
class ConfigAck:
    service: str
    instance: str
    revision: int
    accepted: bool
    config: dict[str, Any]  # what the service now runs with
    error: str = ""
    request_id: str = ""
