"""Outlier exposure: procedurally generated obstacles pasted onto free space, new ones every step.

UON must learn "anything on the road that is not road", not the look of one renderer's objects.
The data loader therefore pastes synthetic obstacles onto road pixels of every crop:

* **where**: a free-space pixel whose camera depth is near a drawn distance (5–110 m, most
  between 10 and 70 m as in Lost and Found); depth comes from the frame's disparity where it has
  one, else from the flat road of its camera model;
* **how big**: a metric height of 5–60 cm (log-uniform) and width of 0.4–3× that, projected by
  the camera: the foot stands on the chosen pixel and the top is the point ``height`` above it
  along the road's up direction (:func:`obstacle_rows`), so the image height is what the rig sees;
* **what**: a random silhouette (ellipse, box with a lit top face, polygon, noise blob, post)
  filled with a random texture (flat colour, road-coloured, noise, stripes, checks, gradient, a
  crop of the frame's own pixels), shaded top-to-bottom, anti-aliased at 4× and downsampled;
* **into the frame**: a soft contact shadow under the foot, the frame's blur and sensor noise,
  labels (obstacle where the matte is ≥ 0.5) and a fresh instance id per paste.

Pure numpy / OpenCV on arrays; :class:`services.uon.data.CropSampler` calls :func:`paste_obstacles`.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import depth_m, road_disparity
from services.uon.labels import FREE, OBSTACLE

PASTED_ID0 = 1_000_000  # instance ids of pasted obstacles start here (rendered ones stay below 65536)
SUPERSAMPLE = 4
SHAPES = ("ellipse", "box", "polygon", "blob", "post")
TEXTURES = ("flat", "road", "noise", "stripes", "checks", "gradient", "crop")


@dataclasses.dataclass
class PasteOptions:
    distance_m: tuple[float, float] = (5.0, 110.0)
    height_m: tuple[float, float] = (0.05, 0.6)
    aspect: tuple[float, float] = (0.4, 3.0)  # width / height
    per_crop: float = 1.5  # mean number of obstacles pasted into one crop (Poisson)
    min_px: float = 1.0  # smallest image height pasted (input px)


@dataclasses.dataclass
class Pasted:
    """What one paste put into the image (input pixels)."""

    instance_id: int
    distance_m: float
    height_m: float
    v_foot: float  # image row of the foot point (camera convention: pixel centres at integers)
    v_top: float  # image row of the top point
    u: float  # column of the foot's centre
    width_px: float


def depth_map(camera: CameraModel, shape: tuple[int, int], disparity: np.ndarray | None = None) -> np.ndarray:
    """Camera depth (m) per pixel: from ``disparity`` where valid, else the camera's flat road; inf above it."""
    h, w = shape
    rows = np.arange(h, dtype=np.float64)[:, None]
    flat = np.broadcast_to(depth_m(road_disparity(rows, camera), camera), (h, w)).astype(np.float32)
    if disparity is None:
        return np.ascontiguousarray(flat)
    d = np.asarray(disparity, np.float32)
    if d.shape != (h, w):
        raise ValueError(f"disparity {d.shape} does not match the image {(h, w)}")
    return np.where(d > 0, depth_m(d, camera).astype(np.float32), flat)


def obstacle_rows(v_foot: float, u: float, depth: float, height_m: float, camera: CameraModel) -> float:
    """Image row of the point ``height_m`` above the road point seen at (u, v_foot) with camera depth ``depth``.

    The road's up direction in camera axes is −(0, cos pitch, sin pitch) (services.common.geometry.
    camera_to_road); the top point is the foot point moved along it and projected again.
    """
    c, s = math.cos(camera.pitch_rad), math.sin(camera.pitch_rad)
    y = (v_foot - camera.v0) / camera.fy * depth
    y_top, z_top = y - height_m * c, depth - height_m * s
    return camera.v0 + camera.fy * y_top / z_top


def draw_distance(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Lost and Found-like distances: 80 % between 10 and 70 m, the rest over the whole range."""
    if rng.random() < 0.8:
        return float(rng.uniform(max(lo, 10.0), min(hi, 70.0)))
    return float(rng.uniform(lo, hi))


def silhouette(rng: np.random.Generator, h: int, w: int, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(alpha, face shading) on an (h, w) supersampled grid; the foot is the bottom row."""
    a = np.zeros((h, w), np.uint8)
    shade = np.ones((h, w), np.float32)
    if kind == "ellipse":
        cv2.ellipse(a, (w // 2, h // 2), (max(1, w // 2 - 1), max(1, h // 2 - 1)), 0, 0, 360, 255, -1)
    elif kind == "box":
        a[:] = 255
        top = int(h * rng.uniform(0.1, 0.35))  # the lit top face seen from above
        shade[:top] = rng.uniform(1.1, 1.5)
        side = int(w * rng.uniform(0.0, 0.35))
        if side:
            shade[top:, -side:] *= rng.uniform(0.6, 0.85)
    elif kind == "polygon":
        n = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(0.55, 1.0, n)
        pts = np.stack([w / 2 + np.cos(ang) * rad * w / 2, h / 2 + np.sin(ang) * rad * h / 2], 1)
        pts[:, 1] = np.clip(pts[:, 1] * h / max(pts[:, 1].max(), 1), 0, h - 1)  # touch the ground
        cv2.fillPoly(a, [pts.astype(np.int32)], 255)
    elif kind == "blob":
        g = rng.normal(size=(max(2, h // 6), max(2, w // 6))).astype(np.float32)
        g = cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        yy, xx = np.mgrid[0:h, 0:w]
        r = ((yy - h / 2) / (h / 2)) ** 2 + ((xx - w / 2) / (w / 2)) ** 2
        a[(g * 0.5 + 1.0 - r) > 0.3] = 255
        a[-max(1, h // 8):, w // 4: 3 * w // 4] = 255  # resting on the ground
    else:  # post: narrow upright, rounded shading across
        x0 = int(w * rng.uniform(0.2, 0.4))
        a[:, x0: w - x0] = 255
        xx = np.linspace(-1, 1, w, dtype=np.float32)
        shade *= (1.0 - 0.4 * xx[None, :] ** 2)
    if not a.any():
        a[h // 4:, w // 4: 3 * w // 4 + 1] = 255
    light = rng.uniform(-0.35, 0.35)  # light from above or below the horizon line of the object
    shade *= (1.0 + light * np.linspace(1, -1, h, dtype=np.float32))[:, None]
    return a.astype(np.float32) / 255.0, shade


def texture(rng: np.random.Generator, h: int, w: int, kind: str, road_rgb: np.ndarray,
            source: np.ndarray) -> np.ndarray:
    """(h, w, 3) float32 0..255 fill of ``kind``; ``road_rgb`` the road colour at the foot, ``source``
    an image to cut crops from."""
    def colour():
        return rng.uniform(0, 255, 3).astype(np.float32) * rng.uniform(0.3, 1.0)

    if kind == "road":
        base = np.clip(road_rgb * rng.uniform(0.75, 1.3) + rng.normal(0, 6, 3), 0, 255).astype(np.float32)
        return np.broadcast_to(base, (h, w, 3)) + rng.normal(0, rng.uniform(2, 10), (h, w, 1)).astype(np.float32)
    if kind == "flat":
        return np.broadcast_to(colour(), (h, w, 3)).copy()
    if kind == "noise":
        cell = rng.uniform(1, max(2, min(h, w) / 3))
        g = rng.normal(size=(max(2, int(h / cell)), max(2, int(w / cell)), 3)).astype(np.float32)
        g = cv2.resize(g, (w, h), interpolation=cv2.INTER_LINEAR)
        return colour()[None, None] + g * rng.uniform(10, 60)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    c1, c2 = colour(), colour()
    if kind == "stripes":
        th, period = rng.uniform(0, np.pi), rng.uniform(4, max(5, max(h, w) / 2))
        m = (np.sin((xx * np.cos(th) + yy * np.sin(th)) * 2 * np.pi / period) > 0).astype(np.float32)
    elif kind == "checks":
        p = rng.uniform(3, max(4, max(h, w) / 3))
        m = ((np.floor(xx / p) + np.floor(yy / p)) % 2).astype(np.float32)
    elif kind == "gradient":
        th = rng.uniform(0, 2 * np.pi)
        m = xx * np.cos(th) + yy * np.sin(th)
        m = (m - m.min()) / max(float(np.ptp(m)), 1e-6)
    else:  # crop of the frame's own pixels, rescaled: scene texture out of place
        sh, sw = source.shape[:2]
        ch, cw = int(rng.integers(4, max(5, sh // 3))), int(rng.integers(4, max(5, sw // 3)))
        y0, x0 = int(rng.integers(0, sh - ch + 1)), int(rng.integers(0, sw - cw + 1))
        return cv2.resize(source[y0:y0 + ch, x0:x0 + cw], (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    return c1[None, None] * m[..., None] + c2[None, None] * (1 - m[..., None])


def frame_noise(image: np.ndarray) -> float:
    """Sensor noise estimate (DN): median absolute Laplacian of the grey image (robust to edges)."""
    g = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    lap = cv2.Laplacian(g, cv2.CV_32F, ksize=1)
    return float(np.median(np.abs(lap)) / 0.6745 / math.sqrt(20.0))


def free_spot(rng, classes, depth, opts, tries: int = 6):
    """(v, u, Z) of a free-space pixel at a distance drawn from ``opts.distance_m``, or None."""
    free = (classes == FREE) & (depth >= opts.distance_m[0]) & (depth <= opts.distance_m[1])
    vs, us = np.nonzero(free)
    if not len(vs):
        return None
    z = depth[vs, us]
    for _ in range(tries):
        target = draw_distance(rng, *opts.distance_m)
        near = np.flatnonzero(np.abs(z - target) < 0.06 * target)
        if len(near):
            k = near[rng.integers(len(near))]
            return int(vs[k]), int(us[k]), float(z[k])
    k = int(rng.integers(len(vs)))
    return int(vs[k]), int(us[k]), float(z[k])


def paste_one(rng: np.random.Generator, image: np.ndarray, classes: np.ndarray, instances: np.ndarray,
              depth: np.ndarray, camera: CameraModel, instance_id: int, opts: PasteOptions | None = None,
              at: tuple[int, int] | None = None, height_m: float | None = None, noise: float | None = None) -> Pasted | None:
    """Paste one obstacle in place (image float32 0..255, classes, instances); None if nowhere fits.

    ``at`` (v, u) and ``height_m`` fix the foot pixel and the size (tests); otherwise both are drawn.
    """
    opts = opts or PasteOptions()
    if at is None:
        spot = free_spot(rng, classes, depth, opts)
        if spot is None:
            return None
        v, u, z = spot
    else:
        v, u = at
        z = float(depth[v, u])
    hm = height_m if height_m is not None else float(math.exp(rng.uniform(*np.log(opts.height_m))))
    # image rows in the camera model's convention (pixel centres at integers): the foot is the bottom
    # edge of row v, the label raster's rows span [r - 0.5, r + 0.5)
    v_top = obstacle_rows(v + 0.5, u, z, hm, camera)
    h_px = (v + 0.5) - v_top
    if h_px < opts.min_px:
        return None
    w_px = max(1.0, h_px * rng.uniform(*opts.aspect) * camera.fx / camera.fy)
    road_rgb = image[v, max(0, u - 2): u + 3].reshape(-1, 3).mean(0)
    _shadow(rng, image, v, u, w_px, h_px)
    alpha = _composite(rng, image, v_top + 0.5, v + 1.0, u + 0.5, w_px, road_rgb, noise)
    if alpha is None:
        return None
    mask, (r0, c0) = alpha
    sub_c = classes[r0:r0 + mask.shape[0], c0:c0 + mask.shape[1]]
    sub_i = instances[r0:r0 + mask.shape[0], c0:c0 + mask.shape[1]]
    sub_c[mask] = OBSTACLE
    sub_i[mask] = instance_id
    return Pasted(instance_id, z, hm, v + 0.5, v_top, float(u), w_px)


def _shadow(rng, image, v, u, w_px, h_px) -> None:
    """Soft dark ellipse on the road under the foot (contact shadow)."""
    H, W = image.shape[:2]
    ax, ay = max(1.0, 0.6 * w_px * rng.uniform(1.0, 1.4)), max(0.7, 0.12 * h_px + 0.6)
    r0, r1 = max(0, int(v - ay - 1)), min(H, int(v + 2 * ay + 2))
    c0, c1 = max(0, int(u - 2 * ax - 1)), min(W, int(u + 2 * ax + 2))
    if r0 >= r1 or c0 >= c1:
        return
    yy, xx = np.mgrid[r0:r1, c0:c1].astype(np.float32)
    d = ((yy - v) / ay) ** 2 + ((xx - u) / ax) ** 2
    k = rng.uniform(0.2, 0.6) * np.clip(1.2 - d, 0, 1)
    image[r0:r1, c0:c1] *= (1 - k)[..., None]


def _composite(rng, image, v_top, v_foot, u_c, w_px, road_rgb, noise):
    """Draw the object over rows [v_top, v_foot) centred on column u_c; returns (label mask, origin)."""
    H, W = image.shape[:2]
    r0, r1 = int(math.floor(v_top)), int(math.ceil(v_foot))
    c0, c1 = int(math.floor(u_c - w_px / 2)), int(math.ceil(u_c + w_px / 2))
    rr0, rr1, cc0, cc1 = max(0, r0), min(H, r1), max(0, c0), min(W, c1)
    if rr0 >= rr1 or cc0 >= cc1:
        return None
    S = SUPERSAMPLE
    hs, ws = (r1 - r0) * S, (c1 - c0) * S
    # the silhouette fills [v_top, v_foot) × [u_c ± w/2] on the supersampled grid of the box
    oy, ox = int(round((v_top - r0) * S)), int(round((u_c - w_px / 2 - c0) * S))
    sh, sw = max(1, int(round((v_foot - v_top) * S))), max(1, int(round(w_px * S)))
    kind = SHAPES[rng.integers(len(SHAPES))]
    a_s, shade_s = silhouette(rng, sh, sw, kind)
    tex = texture(rng, sh, sw, TEXTURES[rng.integers(len(TEXTURES))], road_rgb, image) * shade_s[..., None]
    alpha_big = np.zeros((hs, ws), np.float32)
    col_big = np.zeros((hs, ws, 3), np.float32)
    ye, xe = min(hs, oy + sh), min(ws, ox + sw)
    alpha_big[oy:ye, ox:xe] = a_s[: ye - oy, : xe - ox]
    col_big[oy:ye, ox:xe] = tex[: ye - oy, : xe - ox] * a_s[: ye - oy, : xe - ox, None]
    alpha = cv2.resize(alpha_big, (c1 - c0, r1 - r0), interpolation=cv2.INTER_AREA)
    col = cv2.resize(col_big, (c1 - c0, r1 - r0), interpolation=cv2.INTER_AREA)
    col = col / np.maximum(alpha, 1e-6)[..., None]
    sigma = noise if noise is not None else frame_noise(image.astype(np.uint8) if image.dtype != np.uint8 else image)
    col += rng.normal(0, max(sigma, 0.3), col.shape).astype(np.float32)
    blur = rng.uniform(0.0, 0.6)
    if blur > 0.25:  # the frame's optics: a touch of blur on matte and colour alike
        alpha = cv2.GaussianBlur(alpha, (0, 0), blur)
        col = cv2.GaussianBlur(col, (0, 0), blur)
    a = alpha[rr0 - r0: rr1 - r0, cc0 - c0: cc1 - c0]
    label = a >= 0.5
    if not label.any():  # thinner than half a pixel everywhere: its strongest pixels still hold it
        label = a >= 0.5 * a.max() if a.max() > 0.2 else label
    c = np.clip(col[rr0 - r0: rr1 - r0, cc0 - c0: cc1 - c0], 0, 255)
    region = image[rr0:rr1, cc0:cc1]
    region[:] = region * (1 - a[..., None]) + c * a[..., None]
    return label, (rr0, cc0)


def paste_obstacles(rng: np.random.Generator, image: np.ndarray, classes: np.ndarray, instances: np.ndarray,
                    depth: np.ndarray, camera: CameraModel, opts: PasteOptions | None = None,
                    first_id: int = PASTED_ID0) -> list[Pasted]:
    """Paste a Poisson number of fresh obstacles (in place). ``image`` float32 (H, W, 3) 0..255."""
    opts = opts or PasteOptions()
    if image.dtype != np.float32 or image.shape[:2] != classes.shape or classes.shape != depth.shape:
        raise ValueError(f"paste_obstacles needs float32 image and matching classes/depth, got {image.dtype} "
                         f"{image.shape}, {classes.shape}, {depth.shape}")
    noise = frame_noise(np.clip(image, 0, 255).astype(np.uint8))
    out = []
    for k in range(int(rng.poisson(opts.per_crop))):
        p = paste_one(rng, image, classes, instances, depth, camera, first_id + k, opts, noise=noise)
        if p is not None:
            out.append(p)
    return out
