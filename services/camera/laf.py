"""Lost and Found / Cityscapes file layout: reading and writing stereo frames with ground truth.

Layout under a root folder (``<split>`` is train or test, ``<stem>`` is ``<scene>_<seq:06d>_<frame:06d>``)::

    leftImg8bit/<split>/<scene>/<stem>_leftImg8bit.png      (or leftImg16bit/…_leftImg16bit.png)
    rightImg8bit/<split>/<scene>/<stem>_rightImg8bit.png    (or rightImg16bit/…)
    disparity/<split>/<scene>/<stem>_disparity.png          uint16, d = (p - 1) / 256, p = 0 invalid
    gtCoarse/<split>/<scene>/<stem>_gtCoarse_labelIds.png    0 background, 1 free space, >= 2 obstacle class
    gtCoarse/<split>/<scene>/<stem>_gtCoarse_instanceIds.png class·1000 + index (values < 1000: no instance)
    camera/<split>/<scene>/<stem>_camera.json               extrinsic / intrinsic as in Cityscapes
    gtCoarse/<split>/<scene>/<stem>_gtCoarse_objects.json    only in our renders: exact per-object truth

Left, right and camera are required; the rest is optional (a frame without it still loads).
The reader never needs the objects JSON: per-instance truth is derived from the label images and
the disparity (:func:`obstacle_ground_truth`), as the paper does for the real data.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import depth_m, metric_height_m

_STEM = re.compile(r"^(?P<scene>.+)_(?P<seq>\d{6})_(?P<frame>\d{6})$")


class LafError(ValueError):
    """A Lost and Found folder or file that cannot be read as such (the message names the file)."""


@dataclass(frozen=True, order=True)
class FrameRef:
    scene: str
    seq: int
    frame: int

    @property
    def stem(self) -> str:
        return f"{self.scene}_{self.seq:06d}_{self.frame:06d}"

    @property
    def name(self) -> str:
        """Path of the frame relative to a modality's split folder, without suffix: ``scene/stem``."""
        return f"{self.scene}/{self.stem}"

    @classmethod
    def parse(cls, stem: str, scene: str | None = None) -> "FrameRef":
        m = _STEM.match(stem)
        if m is None:
            raise LafError(f"file stem {stem!r} is not <scene>_<seq:06d>_<frame:06d>")
        return cls(scene or m["scene"], int(m["seq"]), int(m["frame"]))


@dataclass
class ObstacleGT:
    """Ground truth of one obstacle instance as the paper's evaluation needs it."""

    instance_id: int
    class_id: int
    distance_m: float  # depth of the median disparity inside the instance (nan without disparity)
    height_m: float  # image height at that depth (nan without disparity)
    height_px: int  # rows covered by the instance
    bbox: tuple[int, int, int, int]  # (u0, v0, u1, v1), inclusive
    pixels: int


@dataclass
class LafFrame:
    ref: FrameRef
    left: np.ndarray  # (H, W, 3) uint8 RGB
    right: np.ndarray  # (H, W, 3) uint8 RGB
    camera: CameraModel  # at the image's size
    disparity: np.ndarray | None = None  # (H, W) float32 px, 0 invalid
    labels: np.ndarray | None = None  # (H, W) uint8
    instances: np.ndarray | None = None  # (H, W) int32, 0 where no instance
    objects: list[dict] | None = None  # only our renders carry this
    left16: np.ndarray | None = None  # (H, W, 3) uint16 RGB when the folder has 16-bit images

    def instances_gt(self) -> list[ObstacleGT]:
        """Per obstacle instance: distance, height, image height, bbox, pixel count."""
        if self.instances is None:
            return []
        return obstacle_ground_truth(self.instances, self.disparity, self.camera)


def obstacle_ground_truth(instances: np.ndarray, disparity: np.ndarray | None, camera: CameraModel) -> list[ObstacleGT]:
    """Derive per-instance truth from an instance image (class·1000 + index) and a disparity map.

    Distance is the depth of the median valid disparity inside the instance (paper §IV-A); height
    is the instance's row extent at that depth. Sorted by instance id.
    """
    inst = np.asarray(instances)
    out = []
    ids = np.unique(inst[inst >= 1000])
    for iid in ids:
        vs, us = np.nonzero(inst == iid)
        height_px = int(vs.max() - vs.min() + 1)
        dist = hgt = float("nan")
        if disparity is not None:
            d = disparity[vs, us]
            d = d[d > 0]
            if d.size:
                med = float(np.median(d))
                dist = float(depth_m(med, camera))
                hgt = float(metric_height_m(height_px, med, camera))
        out.append(ObstacleGT(instance_id=int(iid), class_id=int(iid) // 1000, distance_m=dist, height_m=hgt,
                              height_px=height_px, bbox=(int(us.min()), int(vs.min()), int(us.max()), int(vs.max())),
                              pixels=int(vs.size)))
    return out


# ---- encodings -----------------------------------------------------------------------------------

def encode_disparity(disparity: np.ndarray) -> np.ndarray:
    """float px (0 invalid) -> uint16 p = d·256 + 1 (0 invalid); valid values below 1/512 px stay valid."""
    d = np.asarray(disparity, dtype=np.float64)
    if (d > (65534 / 256)).any():
        raise ValueError(f"disparity above {65534 / 256:.1f} px cannot be stored in Lost and Found encoding")
    p = np.where(d > 0, np.maximum(np.rint(d * 256.0) + 1, 2), 0)
    return p.astype(np.uint16)


def decode_disparity(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p)
    return np.where(p > 0, (p.astype(np.float32) - 1.0) / 256.0, 0.0).astype(np.float32)


def to_8bit(img16: np.ndarray) -> np.ndarray:
    """16-bit camera images -> 8 bit: 12-bit data (max <= 4095) is shifted by 4, full 16-bit by 8."""
    shift = 4 if int(img16.max(initial=0)) <= 4095 else 8
    return (img16 >> shift).astype(np.uint8)


# ---- paths ---------------------------------------------------------------------------------------

def _path(root: Path, modality: str, split: str, ref: FrameRef, suffix: str) -> Path:
    return root / modality / split / ref.scene / f"{ref.stem}_{suffix}"


def frame_paths(root, split: str, ref: FrameRef) -> dict[str, Path]:
    root = Path(root)
    return {
        "left": _path(root, "leftImg8bit", split, ref, "leftImg8bit.png"),
        "left16": _path(root, "leftImg16bit", split, ref, "leftImg16bit.png"),
        "right": _path(root, "rightImg8bit", split, ref, "rightImg8bit.png"),
        "right16": _path(root, "rightImg16bit", split, ref, "rightImg16bit.png"),
        "disparity": _path(root, "disparity", split, ref, "disparity.png"),
        "labels": _path(root, "gtCoarse", split, ref, "gtCoarse_labelIds.png"),
        "instances": _path(root, "gtCoarse", split, ref, "gtCoarse_instanceIds.png"),
        "camera": _path(root, "camera", split, ref, "camera.json"),
        "objects": _path(root, "gtCoarse", split, ref, "gtCoarse_objects.json"),
    }


def _read_png(path: Path, *, color: bool) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise LafError(f"cannot read image {path}")
    if color:
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        img = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2RGB)
    elif img.ndim == 3:
        img = img[:, :, 0]
    return img


def _write_png(path: Path, img: np.ndarray, *, color: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if color else img
    tmp = path.with_name(path.name + ".tmp.png")
    if not cv2.imwrite(str(tmp), data):
        raise LafError(f"cannot write {path}")
    os.replace(tmp, path)


def _camera_from_json(path: Path, width: int, height: int) -> CameraModel:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise LafError(f"cannot read camera file {path}: {exc}") from None
    sensor = doc.get("sensor") if isinstance(doc, dict) else None
    try:
        if isinstance(sensor, dict) and "width" in sensor and "height" in sensor:
            # our files say at which size the intrinsics hold; scale to the image actually there
            cam = CameraModel.from_cityscapes(doc, int(sensor["width"]), int(sensor["height"]))
            if cam.width != width:
                cam = cam.scaled(width)
        else:
            cam = CameraModel.from_cityscapes(doc, width, height)
            # real Lost and Found intrinsics are for 2048×1024; accept the images downscaled by 2^k
            k = 1
            while cam.u0 > width * 0.75 and k < 16:
                k *= 2
                cam = CameraModel.from_cityscapes(doc, width * k, height * k).scaled(width)
    except Exception as exc:  # ProtoError and friends: say which file
        raise LafError(f"camera file {path}: {exc}") from None
    return dataclasses.replace(cam, height=height)


class LafDataset:
    """A Lost and Found / Cityscapes-layout folder, one split of it.

    Example:
        >>> import tempfile, numpy as np
        >>> from services.common.geometry import LAF_CAMERA_2048
        >>> root = tempfile.mkdtemp()
        >>> cam = LAF_CAMERA_2048.scaled(64)
        >>> img = np.zeros((32, 64, 3), np.uint8)
        >>> paths = write_frame(root, "test", FrameRef("a", 1, 2), left=img, right=img, camera=cam)
        >>> ds = LafDataset(root, "test"); [r.stem for r in ds.frames()]
        ['a_000001_000002']
        >>> ds.load(ds.frames()[0]).labels is None
        True
    """

    def __init__(self, root, split: str = "test"):
        self.root = Path(root)
        self.split = split
        if not (self.root / "leftImg8bit" / split).is_dir() and not (self.root / "leftImg16bit" / split).is_dir():
            raise LafError(f"{self.root} has neither leftImg8bit/{split} nor leftImg16bit/{split}")

    def frames(self) -> list[FrameRef]:
        refs: set[FrameRef] = set()
        for modality, suffix in (("leftImg8bit", "_leftImg8bit.png"), ("leftImg16bit", "_leftImg16bit.png")):
            base = self.root / modality / self.split
            if not base.is_dir():
                continue
            for scene_dir in base.iterdir():
                if not scene_dir.is_dir():
                    continue
                for f in scene_dir.iterdir():
                    if f.name.endswith(suffix):
                        ref = FrameRef.parse(f.name[: -len(suffix)])
                        if ref.scene != scene_dir.name:
                            raise LafError(f"{f} is named for scene {ref.scene!r} but lies in folder {scene_dir.name!r}")
                        refs.add(ref)
        return sorted(refs)

    def __len__(self) -> int:
        return len(self.frames())

    def camera(self, ref: FrameRef, width: int, height: int) -> CameraModel:
        """The rig of frame ``ref`` for images of ``width``×``height``."""
        p = frame_paths(self.root, self.split, ref)["camera"]
        if not p.exists():
            raise LafError(f"frame {ref.stem}: missing camera file {p}")
        return _camera_from_json(p, width, height)

    def load(self, ref: FrameRef, ground_truth: bool = True) -> LafFrame:
        """One frame; ``ground_truth=False`` leaves disparity, labels, instances and objects
        unread (None), which saves decoding three PNGs when nobody needs them."""
        p = frame_paths(self.root, self.split, ref)
        left16 = None
        if p["left"].exists():
            left = _read_png(p["left"], color=True)
        elif p["left16"].exists():
            left16 = _read_png(p["left16"], color=True)
            left = to_8bit(left16)
        else:
            raise LafError(f"frame {ref.stem}: missing left image {p['left']} (nor {p['left16'].name})")
        if p["right"].exists():
            right = _read_png(p["right"], color=True)
        elif p["right16"].exists():
            right = to_8bit(_read_png(p["right16"], color=True))
        else:
            raise LafError(f"frame {ref.stem}: missing right image {p['right']} (nor {p['right16'].name})")
        left, right = left.astype(np.uint8), right.astype(np.uint8)
        H, W = left.shape[:2]
        if right.shape[:2] != (H, W):
            raise LafError(f"{p['right']} is {right.shape[1]}x{right.shape[0]}, left image is {W}x{H}")
        if not p["camera"].exists():
            raise LafError(f"frame {ref.stem}: missing camera file {p['camera']}")
        camera = _camera_from_json(p["camera"], W, H)
        if not ground_truth:
            return LafFrame(ref=ref, left=left, right=right, camera=camera, left16=left16)

        def optional(key: str, read):
            if not p[key].exists():
                return None
            arr = read(p[key])
            if arr.shape[:2] != (H, W):
                raise LafError(f"{p[key]} is {arr.shape[1]}x{arr.shape[0]}, left image is {W}x{H}")
            return arr

        disparity = optional("disparity", lambda f: decode_disparity(_read_png(f, color=False)))
        labels = optional("labels", lambda f: _read_png(f, color=False).astype(np.uint8))
        raw_inst = optional("instances", lambda f: _read_png(f, color=False).astype(np.int32))
        instances = None if raw_inst is None else np.where(raw_inst >= 1000, raw_inst, 0).astype(np.int32)
        objects = None
        if p["objects"].exists():
            try:
                objects = json.loads(p["objects"].read_text())["objects"]
            except (ValueError, KeyError, TypeError) as exc:
                raise LafError(f"cannot read objects file {p['objects']}: {exc}") from None
        return LafFrame(ref=ref, left=left, right=right, camera=camera, disparity=disparity, labels=labels,
                        instances=instances, objects=objects, left16=left16)


def write_frame(root, split: str, ref: FrameRef, *, left: np.ndarray, right: np.ndarray, camera: CameraModel,
                disparity: np.ndarray | None = None, labels: np.ndarray | None = None,
                instances: np.ndarray | None = None, objects: list[dict] | None = None) -> dict[str, Path]:
    """Write one frame in the layout; :meth:`LafDataset.load` gives it back (disparity to 1/512 px)."""
    H, W = left.shape[:2]
    for name, arr in (("right", right), ("disparity", disparity), ("labels", labels), ("instances", instances)):
        if arr is not None and arr.shape[:2] != (H, W):
            raise ValueError(f"{name} is {arr.shape[:2]}, left image is {(H, W)}")
    if (camera.width, camera.height) != (W, H):
        raise ValueError(f"camera is for {camera.width}x{camera.height}, images are {W}x{H}")
    if left.dtype != np.uint8 or right.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {left.dtype}/{right.dtype}")
    p = frame_paths(root, split, ref)
    _write_png(p["left"], left, color=True)
    _write_png(p["right"], right, color=True)
    doc = camera.to_cityscapes()
    doc["sensor"] = {"width": W, "height": H}
    p["camera"].parent.mkdir(parents=True, exist_ok=True)
    p["camera"].write_text(json.dumps(doc, indent=1))
    written = {k: p[k] for k in ("left", "right", "camera")}
    if disparity is not None:
        _write_png(p["disparity"], encode_disparity(disparity), color=False)
        written["disparity"] = p["disparity"]
    if labels is not None:
        _write_png(p["labels"], labels.astype(np.uint8), color=False)
        written["labels"] = p["labels"]
    if instances is not None:
        inst = np.asarray(instances)
        if inst.max(initial=0) > 65535 or inst.min(initial=0) < 0 or ((inst > 0) & (inst < 1000)).any():
            raise ValueError("instance ids must be 0 or class·1000 + index within uint16")
        # Cityscapes convention: pixels without an instance carry their label id
        raw = np.where(inst >= 1000, inst, 0 if labels is None else labels).astype(np.uint16)
        _write_png(p["instances"], raw, color=False)
        written["instances"] = p["instances"]
    if objects is not None:
        p["objects"].parent.mkdir(parents=True, exist_ok=True)
        p["objects"].write_text(json.dumps({"objects": objects}, indent=1))
        written["objects"] = p["objects"]
    return written
