"""Training data for the UON network: frames in memory, crops and augmentation (numpy / OpenCV).

Frames come from a Lost and Found style folder (:class:`services.camera.laf.LafDataset`) and are
kept in memory at the training width. Training samples are crops: with probability
``p_obstacle`` a crop is placed around a randomly chosen obstacle instance (chosen uniformly over
instances, so small far objects are seen as often as near ones), otherwise anywhere from a little
above the road's top row down to the image bottom (the sky holds nothing to learn). Augmentation:
random scale, horizontal flip, photometric changes (brightness, contrast, gamma, saturation,
per-channel gain, noise, blur).

Outlier exposure (:mod:`services.uon.composite`): every crop gets freshly generated obstacles
pasted on its free-space pixels at distances and sizes the frame's camera (and disparity, where it
has one) turns into image sizes, so every step sees new obstacles. Domain randomisation then
changes everything else: exposure, gamma, contrast, white balance, saturation, vignetting, haze,
lens and motion blur, sensor noise and JPEG artefacts.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pathlib

import cv2
import numpy as np

from proto.messages import CameraModel
from services.uon.composite import PASTED_ID0, PasteOptions, depth_map, frame_noise, paste_obstacles
from services.uon.decals import DecalOptions, paint_decals
from services.uon.labels import OBSTACLE, classes_from_labels

log = logging.getLogger(__name__)


@dataclasses.dataclass
class Frame:
    """One training frame at training resolution."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    classes: np.ndarray  # (H, W) uint8 UON class indices
    instances: np.ndarray  # (H, W) int32, 0 = none
    name: str = ""
    camera: CameraModel | None = None  # the rig at this frame's size (None: no obstacles are pasted)
    disparity: np.ndarray | None = None  # (H, W) float16 px at this size, 0 invalid; None: flat road

    def __post_init__(self) -> None:
        if self.image.ndim != 3 or self.image.shape[2] != 3 or self.image.dtype != np.uint8:
            raise ValueError(f"frame {self.name}: image must be (H, W, 3) uint8, got {self.image.dtype} {self.image.shape}")
        if self.classes.shape != self.image.shape[:2] or self.instances.shape != self.image.shape[:2]:
            raise ValueError(f"frame {self.name}: labels {self.classes.shape} / instances {self.instances.shape} "
                             f"do not match image {self.image.shape[:2]}")
        obst = (self.classes == OBSTACLE) & (self.instances > 0)
        self.obstacle_ids = np.unique(self.instances[obst])
        rows = np.nonzero((self.classes != 2).any(axis=1))[0]  # rows holding road or obstacle
        self.road_top = int(rows[0]) if len(rows) else self.image.shape[0] // 2
        self._pixels: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if self.camera is not None and (self.camera.width, self.camera.height) != (self.image.shape[1], self.image.shape[0]):
            raise ValueError(f"frame {self.name}: camera is {self.camera.width}x{self.camera.height}, "
                             f"image is {self.image.shape[1]}x{self.image.shape[0]}")

    def depth(self, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        """Camera depth (m) of the window [y0:y1, x0:x1] (disparity where valid, else flat road)."""
        cam = dataclasses.replace(self.camera, v0=self.camera.v0 - y0, u0=self.camera.u0 - x0,
                                  width=x1 - x0, height=y1 - y0)
        d = None if self.disparity is None else self.disparity[y0:y1, x0:x1].astype(np.float32)
        return depth_map(cam, (y1 - y0, x1 - x0), d), cam

    def pixels_of(self, instance_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of an instance's pixels, computed once."""
        key = int(instance_id)
        if key not in self._pixels:
            self._pixels[key] = np.nonzero(self.instances == key)
        return self._pixels[key]


def to_rgb8(image: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, 3), uint8 or uint16 -> (H, W, 3) uint8."""
    img = np.asarray(image)
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ValueError(f"image must be uint8 or uint16, got {img.dtype}")
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got {img.shape}")
    return img


def frame_from_arrays(left: np.ndarray, labels: np.ndarray, instances: np.ndarray | None,
                      width: int | None = None, name: str = "", camera: CameraModel | None = None,
                      disparity: np.ndarray | None = None) -> Frame:
    """A training frame from a left image and Lost and Found labels, resized to ``width``
    (``camera`` at the image's size and ``disparity`` in its pixels are resized with it)."""
    img = to_rgb8(left)
    cls = classes_from_labels(labels)
    inst = np.zeros(cls.shape, np.int32) if instances is None else np.asarray(instances, dtype=np.int32)
    disp = None if disparity is None else np.asarray(disparity, np.float32)
    if width and width < img.shape[1]:  # only ever downscaled: upsampling adds nothing to learn from
        s = width / img.shape[1]
        h = int(round(img.shape[0] * s))
        img = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
        cls = cv2.resize(cls, (width, h), interpolation=cv2.INTER_NEAREST)
        inst = cv2.resize(inst, (width, h), interpolation=cv2.INTER_NEAREST)
        if disp is not None:
            disp = cv2.resize(disp, (width, h), interpolation=cv2.INTER_NEAREST) * np.float32(s)
        if camera is not None:
            camera = camera.scaled(width)
            camera = dataclasses.replace(camera, height=h)
    return Frame(np.ascontiguousarray(img), cls, inst, name, camera,
                 None if disp is None else disp.astype(np.float16))


def load_frames(root: str | pathlib.Path, split: str, width: int | None = None, limit: int | None = None,
                progress: bool = True) -> list[Frame]:
    """All frames of ``split`` under ``root`` (Lost and Found layout) in memory at ``width``."""
    from tqdm import tqdm

    from services.camera.laf import LafDataset
    from services.camera.synth.styles import check_trainable

    ds = LafDataset(root, split)
    refs = list(ds.frames())
    if limit:
        refs = refs[:limit]
    if not refs:
        raise ValueError(f"no frames in split {split!r} under {root}")
    out = []
    for ref in tqdm(refs, desc=f"loading {split}", unit="frame", disable=not progress):
        check_trainable(ref.scene)  # held-out render styles measure generalisation; never train on them
        f = ds.load(ref)
        if f.labels is None:
            raise ValueError(f"frame {ref} of {root} has no labels; training needs gtCoarse label images")
        out.append(frame_from_arrays(f.left, f.labels, f.instances, width, name=str(ref), camera=f.camera,
                                     disparity=f.disparity))
    return out


@dataclasses.dataclass
class Augment:
    scale_min: float = 0.7
    scale_max: float = 1.4
    flip: bool = True
    photometric: bool = True
    p_obstacle: float = 0.6  # share of crops centred on an obstacle instance
    paste: PasteOptions | None = dataclasses.field(default_factory=PasteOptions)  # None: no outlier exposure
    decals: DecalOptions | None = None  # road markings painted as free space (hard negatives); None: none
    p_retexture: float = 0.3  # share of crops whose free space gets a random surface texture blended in
    p_channel_swap: float = 0.15  # share of crops with permuted colour channels (palette randomisation)


class CropSampler:
    """Draws augmented (image, classes) crops of ``crop_hw`` from ``frames`` with its own RNG."""

    def __init__(self, frames: list[Frame], crop_hw: tuple[int, int], seed: int = 0, aug: Augment | None = None):
        if not frames:
            raise ValueError("CropSampler needs at least one frame")
        self.frames = frames
        self.crop_h, self.crop_w = crop_hw
        self.aug = aug or Augment()
        self.rng = np.random.default_rng(seed)
        self.with_obstacles = [i for i, f in enumerate(frames) if len(f.obstacle_ids)]

    def batch(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3, h, w) float32 images 0..255 and (n, h, w) int64 class indices."""
        imgs = np.empty((n, 3, self.crop_h, self.crop_w), np.float32)
        cls = np.empty((n, self.crop_h, self.crop_w), np.int64)
        for i in range(n):
            img, c = self.sample()
            imgs[i] = img.transpose(2, 0, 1)
            cls[i] = c
        return imgs, cls

    def sample(self) -> tuple[np.ndarray, np.ndarray]:
        rng, aug = self.rng, self.aug
        on_obstacle = self.with_obstacles and rng.random() < aug.p_obstacle
        frame = self.frames[rng.choice(self.with_obstacles) if on_obstacle else rng.integers(len(self.frames))]
        H, W = frame.classes.shape
        scale = math.exp(rng.uniform(math.log(aug.scale_min), math.log(aug.scale_max)))
        # window in the source image; the crop is this window resized by `scale`
        wh = min(H, max(8, int(round(self.crop_h / scale))))
        ww = min(W, max(8, int(round(self.crop_w / scale))))
        if on_obstacle and len(frame.obstacle_ids):
            ys, xs = frame.pixels_of(rng.choice(frame.obstacle_ids))
            k = rng.integers(len(ys))
            cy = ys[k] + rng.uniform(-0.35, 0.35) * wh
            cx = xs[k] + rng.uniform(-0.4, 0.4) * ww
            y0, x0 = int(cy - wh / 2), int(cx - ww / 2)
        else:
            lo = max(0, frame.road_top - wh // 2)
            y0 = int(rng.integers(lo, max(lo, H - wh) + 1))
            x0 = int(rng.integers(0, W - ww + 1))
        y0 = int(np.clip(y0, 0, H - wh))
        x0 = int(np.clip(x0, 0, W - ww))
        img = frame.image[y0:y0 + wh, x0:x0 + ww]
        c = frame.classes[y0:y0 + wh, x0:x0 + ww]
        if aug.paste is not None and frame.camera is not None:
            img, c = self._paste(frame, img, c, y0, x0)
        if rng.random() < aug.p_retexture:
            img = retexture_free_space(rng, img, c)
        if rng.random() < aug.p_channel_swap:
            img = np.ascontiguousarray(img[:, :, rng.permutation(3)])
        size = (self.crop_w, self.crop_h)
        if (wh, ww) != (self.crop_h, self.crop_w):
            img = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR if scale > 1 else cv2.INTER_AREA)
            c = cv2.resize(c, size, interpolation=cv2.INTER_NEAREST)
        if aug.flip and rng.random() < 0.5:
            img, c = img[:, ::-1], c[:, ::-1]
        img = photometric(img, rng) if aug.photometric else img.astype(np.float32)
        return img, c

    def _paste(self, frame: Frame, img: np.ndarray, c: np.ndarray, y0: int, x0: int):
        """Fresh markings, then obstacles, on the window's free space (copies; the frame stays clean)."""
        h, w = c.shape
        depth, cam = frame.depth(y0, y0 + h, x0, x0 + w)
        work = img.astype(np.float32)
        c = c.copy()
        inst = frame.instances[y0:y0 + h, x0:x0 + w].copy()
        if self.aug.decals is not None:
            paint_decals(self.rng, work, c, depth, cam, self.aug.decals, noise=frame_noise(img))
        paste_obstacles(self.rng, work, c, inst, depth, cam, self.aug.paste, PASTED_ID0)
        return np.clip(work + 0.5, 0, 255).astype(np.uint8), c


def retexture_free_space(rng: np.random.Generator, img: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Blend a random surface texture (noise, stripes, checks, cells, gradient, flat tint, a crop of
    the frame) into the free-space pixels: free space is the drivable surface whatever it looks like
    (asphalt, concrete slabs, chip seal, cobbles); the road's own shading and markings show through."""
    from services.uon.composite import TEXTURES, texture
    from services.uon.labels import FREE

    free = classes == FREE
    if not free.any():
        return img
    h, w = classes.shape
    kind = TEXTURES[rng.integers(len(TEXTURES))]
    road_rgb = img[free].reshape(-1, 3).mean(0).astype(np.float32)
    tex = texture(rng, h, w, kind, road_rgb, img)
    x = img.astype(np.float32)
    a = np.float32(rng.uniform(0.2, 0.6))
    if rng.random() < 0.5:  # modulate: keeps the road's shading, changes its pattern and colour
        new = x * (0.5 + tex / np.float32(255.0))
    else:
        new = x * (1 - a) + tex * a
    x[free] = new[free]
    return np.clip(x, 0, 255).astype(np.uint8)


def photometric(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(h, w, 3) uint8 -> float32 0..255 with a random camera: exposure, gamma, contrast, white
    balance, saturation, vignetting, haze, lens or motion blur, sensor noise, JPEG artefacts.

    Gamma, contrast, exposure and white balance are one per-channel lookup table (cheap on uint8);
    the rest follow in float, JPEG last (it acts on what the sensor delivered).
    """
    levels = np.arange(256, dtype=np.float32) / 255.0
    curve = (levels ** rng.uniform(0.6, 1.6) - 0.5) * rng.uniform(0.6, 1.35) + 0.5 + rng.uniform(-0.15, 0.15)
    lut = np.clip(curve[:, None] * rng.uniform(0.85, 1.15, size=3)[None, :] * 255.0, 0, 255)
    x = cv2.LUT(np.ascontiguousarray(img), lut.astype(np.uint8).reshape(256, 1, 3)).astype(np.float32)
    grey = x.mean(axis=2, keepdims=True)
    x = grey + (x - grey) * np.float32(rng.uniform(0.3, 1.5))
    h, w = x.shape[:2]
    if rng.random() < 0.3:  # vignetting: radial fall-off from a random centre
        yy, xx = np.ogrid[0:h, 0:w]
        cy, cx = rng.uniform(0.3, 0.7) * h, rng.uniform(0.3, 0.7) * w
        r2 = ((yy - cy) / max(h, w)) ** 2 + ((xx - cx) / max(h, w)) ** 2
        x *= (1.0 - rng.uniform(0.2, 0.8) * r2).astype(np.float32)[..., None]
    if rng.random() < 0.2:  # haze: veil towards a bright grey-ish colour
        k = np.float32(rng.uniform(0.05, 0.35))
        x = x * (1 - k) + k * rng.uniform(150, 240, 3).astype(np.float32)
    b = rng.random()
    if b < 0.2:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.4, 1.2))
    elif b < 0.3:  # motion blur along a random direction
        n = int(rng.integers(3, 8))
        kern = np.zeros((n, n), np.float32)
        kern[n // 2] = 1.0 / n
        rot = cv2.getRotationMatrix2D((n / 2 - 0.5, n / 2 - 0.5), float(rng.uniform(0, 180)), 1.0)
        kern = cv2.warpAffine(kern, rot, (n, n))
        x = cv2.filter2D(x, -1, kern / max(float(kern.sum()), 1e-6))
    sigma = rng.uniform(0.0, 7.0)
    if sigma > 0.5:
        noise = np.empty_like(x)
        cv2.setRNGSeed(int(rng.integers(2**31)))  # cv2's generator is fast; seeded from ours for repeatability
        cv2.randn(noise, 0.0, sigma)
        x += noise
    np.clip(x, 0, 255, out=x)
    if rng.random() < 0.3:
        ok, buf = cv2.imencode(".jpg", x.astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 90))])
        x = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).astype(np.float32)
    return x
