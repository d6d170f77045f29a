"""What a synthetic scene contains: plain dataclasses, no rendering.

Coordinates are the *road frame* of DESIGN §3 anchored at the left camera's foot point: ``s`` lateral
(m, right positive) measured from the camera's path, which may curve (``RoadSpec.curve_per_m``), ``y``
up (m) over the flat reference plane, ``z`` forward (m). An object at (``distance_m``, ``lateral_m``)
stands at z = distance_m, x = xc(z) + lateral_m where xc is the path's lateral offset, on the road
surface height at that distance.

Train and test scenes are drawn from disjoint palettes (see :data:`PALETTES`) as well as disjoint
seeds, so a detector cannot pass the test by remembering training colours.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from proto.messages import CameraModel
from services.common.geometry import LAF_CAMERA_2048

RGB = tuple[float, float, float]

# obstacle shape -> Lost and Found style label id (>= 2); 0 background, 1 free space
SHAPE_CLASS: dict[str, int] = {
    "box": 2, "crate": 3, "timber": 4, "tyre": 5, "tyre_flat": 6, "cone": 7, "ball": 8, "cap": 9, "bin": 10,
}
SHAPES = tuple(SHAPE_CLASS)
MARKING_KINDS = ("rect", "text", "arrow", "zebra", "manhole", "patch", "wet")
WALL_KINDS = ("facade", "hedge", "fence")
PROP_KINDS = ("car", "pedestrian", "pole", "tree")


@dataclass
class RoadProfileSpec:
    """Longitudinal road profile: flat, or a vertical curve of ``curvature_per_m`` (1/m, > 0).

    Flat up to ``start_m``; then height ``±curvature/2·(z−start)²`` over ``length_m`` (crest falls away,
    sag rises); then a straight grade continuing the slope.
    """

    kind: str = "flat"
    curvature_per_m: float = 0.0
    start_m: float = 20.0
    length_m: float = 60.0

    def __post_init__(self) -> None:
        if self.kind not in ("flat", "crest", "sag"):
            raise ValueError(f"road profile kind must be flat, crest or sag, got {self.kind!r}")
        if self.curvature_per_m < 0 or self.length_m <= 0:
            raise ValueError(f"road profile needs curvature_per_m >= 0 and length_m > 0, got {self}")

    def segments(self) -> list[tuple[float, float, float, float, float]]:
        """Pieces (z0, z1, a, b, c) with height h(z) = a·z² + b·z + c on [z0, z1)."""
        if self.kind == "flat" or self.curvature_per_m == 0:
            return [(-np.inf, np.inf, 0.0, 0.0, 0.0)]
        k = self.curvature_per_m * (-1.0 if self.kind == "crest" else 1.0)
        s, L = self.start_m, self.length_m
        return [
            (-np.inf, s, 0.0, 0.0, 0.0),
            (s, s + L, k / 2, -k * s, k * s * s / 2),
            (s + L, np.inf, 0.0, k * L, k * L * L / 2 - k * L * (s + L)),
        ]

    def height(self, z):
        """Road height (m) at forward distance z (m), vectorised."""
        z = np.asarray(z, dtype=np.float64)
        out = np.zeros_like(z)
        for z0, z1, a, b, c in self.segments():
            m = (z >= z0) & (z < z1)
            out = np.where(m, a * z * z + b * z + c, out)
        return out

    def slope(self, z):
        """dh/dz at z."""
        z = np.asarray(z, dtype=np.float64)
        out = np.zeros_like(z)
        for z0, z1, a, b, _ in self.segments():
            m = (z >= z0) & (z < z1)
            out = np.where(m, 2 * a * z + b, out)
        return out


@dataclass
class LaneLineSpec:
    lateral_m: float
    width_m: float = 0.12
    dash_m: float = 3.0  # painted length of a dash
    gap_m: float = 6.0  # 0: solid line
    phase_m: float = 0.0
    color: RGB = (0.85, 0.85, 0.82)


@dataclass
class RoadSpec:
    left_m: float = 5.25  # camera path to the left curb
    right_m: float = 1.75  # camera path to the right curb
    curb_height_m: float = 0.12
    sidewalk_m: float = 2.5
    curve_per_m: float = 0.0  # path curvature (1/m): xc(z) = curve/2·z²
    asphalt: RGB = (0.22, 0.22, 0.23)
    grain: float = 0.35  # relative contrast of the asphalt grain
    blotch: float = 0.15  # relative contrast of metre-scale repairs and wear
    tracks: float = 0.08  # darkening of the wheel tracks
    lanes: list[LaneLineSpec] = field(default_factory=list)
    profile: RoadProfileSpec = field(default_factory=RoadProfileSpec)
    sidewalk: RGB = (0.45, 0.44, 0.42)
    grass: RGB = (0.16, 0.24, 0.10)


@dataclass
class WallSpec:
    """A vertical strip along one side: facade, hedge or (see-through) fence, on the sidewalk level."""

    side: int  # -1 left, +1 right
    lateral_m: float  # |s| of the wall line (m)
    z0_m: float
    z1_m: float
    height_m: float
    kind: str = "facade"
    color: RGB = (0.5, 0.45, 0.4)

    def __post_init__(self) -> None:
        if self.kind not in WALL_KINDS or self.side not in (-1, 1) or self.z1_m <= self.z0_m:
            raise ValueError(f"bad wall {self}")


@dataclass
class ObstacleSpec:
    """One unexpected obstacle (labelled class SHAPE_CLASS[shape], an instance of its own)."""

    shape: str
    distance_m: float
    lateral_m: float
    width_m: float
    height_m: float
    depth_m: float
    color: RGB = (0.5, 0.35, 0.2)
    yaw_rad: float = 0.0
    texture: float = 0.25  # relative contrast of the surface texture

    def __post_init__(self) -> None:
        if self.shape not in SHAPE_CLASS:
            raise ValueError(f"obstacle shape must be one of {SHAPES}, got {self.shape!r}")
        if min(self.width_m, self.height_m, self.depth_m) <= 0 or self.distance_m <= 0:
            raise ValueError(f"obstacle needs positive size and distance, got {self}")

    @property
    def class_id(self) -> int:
        return SHAPE_CLASS[self.shape]


@dataclass
class MarkingSpec:
    """Something flat on the road that is *not* an obstacle (paint, text, repairs, manholes, wet spots)."""

    kind: str
    distance_m: float
    lateral_m: float
    width_m: float
    length_m: float
    color: RGB = (0.85, 0.85, 0.82)
    yaw_rad: float = 0.0
    text: str = "STOP"

    def __post_init__(self) -> None:
        if self.kind not in MARKING_KINDS:
            raise ValueError(f"marking kind must be one of {MARKING_KINDS}, got {self.kind!r}")
        if self.width_m <= 0 or self.length_m <= 0:
            raise ValueError(f"marking needs positive size, got {self}")


@dataclass
class ShadowSpec:
    """A flat cast shadow on the ground from something out of view (tree, pole, bridge)."""

    distance_m: float
    lateral_m: float
    width_m: float
    length_m: float
    shape: str = "rect"  # rect | ellipse | blobs (tree crown)
    darkness: float = 0.85  # fraction of the sun light removed
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.shape not in ("rect", "ellipse", "blobs") or not 0 <= self.darkness <= 1:
            raise ValueError(f"bad shadow {self}")


@dataclass
class PropSpec:
    """Background things on or beside the road: parked cars, pedestrians, poles, trees (label 0)."""

    kind: str
    distance_m: float
    lateral_m: float
    yaw_rad: float = 0.0
    color: RGB = (0.6, 0.1, 0.1)
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in PROP_KINDS:
            raise ValueError(f"prop kind must be one of {PROP_KINDS}, got {self.kind!r}")


@dataclass
class LightSpec:
    sun_elevation_rad: float = 0.7
    sun_azimuth_rad: float = 0.6  # 0: sun straight ahead, > 0 to the right
    sun: float = 0.75  # direct irradiance factor
    ambient: float = 0.45
    sky_top: RGB = (0.35, 0.55, 0.9)
    sky_horizon: RGB = (0.8, 0.85, 0.9)
    clouds: float = 0.3
    sun_rgb: RGB = (1.0, 1.0, 1.0)  # colour of the direct light (style B; style A's light is grey)
    ambient_rgb: RGB = (1.0, 1.0, 1.0)
    haze_m: float = 1e9  # distance where haze takes 63 % of the radiance (style B)


@dataclass
class SensorSpec:
    exposure: float = 1.0  # scene radiance 1.0 -> 255 DN at exposure 1
    right_gain: float = 1.0  # right/left gain ratio
    right_offset_dn: float = 0.0
    gamma: float = 1.0 / 1.6


@dataclass
class SceneSpec:
    seed: int = 0  # texture seed: same seed, same world
    style: str = "A"  # render style family (services.camera.synth.styles): which generators draw the look
    road: RoadSpec = field(default_factory=RoadSpec)
    walls: list[WallSpec] = field(default_factory=list)
    obstacles: list[ObstacleSpec] = field(default_factory=list)
    markings: list[MarkingSpec] = field(default_factory=list)
    shadows: list[ShadowSpec] = field(default_factory=list)
    props: list[PropSpec] = field(default_factory=list)
    light: LightSpec = field(default_factory=LightSpec)
    sensor: SensorSpec = field(default_factory=SensorSpec)
    backdrop_m: float = 400.0  # distance of the tree line / hills closing the view
    backdrop_height_m: float = 12.0
    backdrop: RGB = (0.18, 0.24, 0.16)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def default_lanes(road: RoadSpec) -> list[LaneLineSpec]:
    """Solid edge lines and a dashed centre line for a two-lane road."""
    centre = road.right_m - 3.5 if road.left_m + road.right_m > 5.0 else (road.right_m - road.left_m) / 2
    return [
        LaneLineSpec(lateral_m=-road.left_m + 0.25, gap_m=0.0),
        LaneLineSpec(lateral_m=road.right_m - 0.25, gap_m=0.0),
        LaneLineSpec(lateral_m=centre, dash_m=3.0, gap_m=6.0),
    ]


def simple_scene(obstacles=(), markings=(), shadows=(), profile="flat", *, props=(), walls=True,
                 seed: int = 7, curvature_per_m: float = 1e-3, lanes: bool = True) -> SceneSpec:
    """A plain, well-lit straight road for algorithm tests.

    ``obstacles``/``markings``/``shadows`` take specs or keyword dicts for them; ``profile`` is
    "flat", "crest", "sag" or a :class:`RoadProfileSpec`. No exposure difference between the cameras.

    Example:
        >>> s = simple_scene(obstacles=[dict(shape="box", distance_m=20, lateral_m=0, width_m=0.3,
        ...                                  height_m=0.2, depth_m=0.3)], profile="crest")
        >>> s.obstacles[0].class_id, s.road.profile.kind
        (2, 'crest')
    """
    prof = profile if isinstance(profile, RoadProfileSpec) else RoadProfileSpec(
        kind=profile, curvature_per_m=0.0 if profile == "flat" else curvature_per_m, start_m=15.0, length_m=50.0)
    road = RoadSpec(profile=prof)
    if lanes:
        road.lanes = default_lanes(road)
    # sun behind the camera: obstacle faces are lit and no wall shadow reaches the road
    spec = SceneSpec(seed=seed, road=road, light=LightSpec(sun_elevation_rad=0.8, sun_azimuth_rad=2.6))
    spec.obstacles = [o if isinstance(o, ObstacleSpec) else ObstacleSpec(**o) for o in obstacles]
    spec.markings = [m if isinstance(m, MarkingSpec) else MarkingSpec(**m) for m in markings]
    spec.shadows = [s if isinstance(s, ShadowSpec) else ShadowSpec(**s) for s in shadows]
    spec.props = [p if isinstance(p, PropSpec) else PropSpec(**p) for p in props]
    if walls:
        edge_l, edge_r = road.left_m + road.sidewalk_m, road.right_m + road.sidewalk_m
        spec.walls = [
            WallSpec(-1, edge_l + 1.0, 0.0, 60.0, 9.0, "facade", (0.62, 0.55, 0.45)),
            WallSpec(-1, edge_l + 1.0, 68.0, 160.0, 12.0, "facade", (0.55, 0.58, 0.6)),
            WallSpec(1, edge_r + 0.5, 0.0, 45.0, 1.6, "hedge", (0.12, 0.25, 0.08)),
            WallSpec(1, edge_r + 4.0, 50.0, 200.0, 10.0, "facade", (0.7, 0.66, 0.6)),
        ]
    return spec


# ---- random scenes -------------------------------------------------------------------------------

# Disjoint train / test palettes: asphalt tones, obstacle colours and facade colours.
PALETTES: dict[str, dict[str, list[RGB]]] = {
    "train": {
        "asphalt": [(0.20, 0.20, 0.21), (0.27, 0.26, 0.25), (0.16, 0.16, 0.17), (0.31, 0.31, 0.32)],
        "obstacle": [(0.55, 0.35, 0.18), (0.7, 0.1, 0.08), (0.1, 0.3, 0.6), (0.85, 0.8, 0.7), (0.2, 0.5, 0.2),
                     (0.9, 0.6, 0.1), (0.45, 0.45, 0.47), (0.06, 0.06, 0.06)],
        "facade": [(0.62, 0.55, 0.45), (0.5, 0.5, 0.52), (0.75, 0.7, 0.62), (0.45, 0.3, 0.25)],
    },
    "test": {
        "asphalt": [(0.23, 0.23, 0.22), (0.18, 0.19, 0.2), (0.29, 0.28, 0.28)],
        "obstacle": [(0.6, 0.45, 0.25), (0.55, 0.12, 0.3), (0.15, 0.4, 0.45), (0.78, 0.78, 0.8), (0.35, 0.55, 0.1),
                     (0.95, 0.45, 0.05), (0.35, 0.33, 0.3), (0.04, 0.05, 0.05)],
        "facade": [(0.68, 0.6, 0.5), (0.55, 0.56, 0.6), (0.5, 0.38, 0.3)],
    },
    # style C (a second training look): bleached and dark-tar asphalt, brick pavers, dirt, earthy and signal obstacles
    "C": {
        "asphalt": [(0.36, 0.35, 0.34), (0.12, 0.12, 0.13), (0.26, 0.24, 0.22), (0.2, 0.22, 0.25)],
        "obstacle": [(0.8, 0.2, 0.15), (0.2, 0.2, 0.75), (0.95, 0.95, 0.95), (0.3, 0.25, 0.2), (0.6, 0.7, 0.3),
                     (1.0, 0.75, 0.0), (0.15, 0.15, 0.15), (0.5, 0.3, 0.5)],
        "facade": [(0.7, 0.5, 0.3), (0.4, 0.42, 0.4), (0.85, 0.8, 0.85), (0.55, 0.25, 0.2)],
        "sidewalk": [(0.55, 0.3, 0.22), (0.5, 0.47, 0.33)],
        "grass": [(0.4, 0.32, 0.2), (0.25, 0.3, 0.15)],
        "backdrop": [(0.2, 0.26, 0.15), (0.45, 0.45, 0.5)],
    },
    # style B (held out): concrete, red and blue-grey surfaces, saturated and pastel obstacles
    "B": {
        "asphalt": [(0.42, 0.40, 0.36), (0.34, 0.24, 0.21), (0.24, 0.26, 0.31), (0.41, 0.37, 0.26)],
        "obstacle": [(0.45, 0.15, 0.6), (0.1, 0.65, 0.7), (0.95, 0.55, 0.7), (0.5, 0.5, 0.15), (0.05, 0.35, 0.3),
                     (0.98, 0.9, 0.3), (0.6, 0.62, 0.7), (0.25, 0.12, 0.08)],
        "facade": [(0.8, 0.45, 0.35), (0.35, 0.45, 0.55), (0.9, 0.86, 0.75), (0.3, 0.32, 0.22)],
        "sidewalk": [(0.6, 0.5, 0.45), (0.38, 0.4, 0.45)],
        "grass": [(0.32, 0.3, 0.22), (0.27, 0.2, 0.12)],
        "backdrop": [(0.3, 0.3, 0.36), (0.26, 0.22, 0.18)],
    },
}


def random_camera(rng: np.random.Generator, width: int = 1024, height: int | None = None) -> CameraModel:
    """The Lost and Found rig with a per-scene jitter of height, pitch, baseline and focal length."""
    base = LAF_CAMERA_2048
    f = base.fx * rng.uniform(0.97, 1.03)
    cam = dataclasses.replace(
        base, fx=f, fy=f, baseline_m=base.baseline_m * rng.uniform(0.97, 1.03),
        height_m=base.height_m + rng.uniform(-0.06, 0.06), pitch_rad=base.pitch_rad + rng.uniform(-0.02, 0.02),
        u0=base.u0 + rng.uniform(-8, 8), v0=base.v0 + rng.uniform(-8, 8),
    ).scaled(width)
    return fit_height(cam, height)


def fit_height(cam: CameraModel, height: int | None) -> CameraModel:
    """Crop or pad the image rows symmetrically to ``height`` (the principal point moves with them)."""
    if height is None or height == cam.height:
        return cam
    return dataclasses.replace(cam, v0=cam.v0 + (height - cam.height) / 2, height=int(height))


def _tint(rng: np.random.Generator, rgb, lo: float, hi: float, hue: float) -> RGB:
    """Scale a colour by a common factor in [lo, hi] and each channel by 1 ± hue."""
    k = rng.uniform(lo, hi)
    return tuple(float(np.clip(c * k * rng.uniform(1 - hue, 1 + hue), 0.0, 1.0)) for c in rgb)


def _distance(rng: np.random.Generator) -> float:
    # Lost and Found: 5-110 m, most instances between 10 and 70 m
    if rng.random() < 0.8:
        return float(rng.uniform(10, 70))
    return float(rng.choice([rng.uniform(5, 10), rng.uniform(70, 110)]))


def random_obstacle(rng: np.random.Generator, split: str, road: RoadSpec, palette: dict) -> ObstacleSpec:
    shape = str(rng.choice(SHAPES, p=[0.22, 0.12, 0.1, 0.1, 0.06, 0.1, 0.1, 0.08, 0.12]))
    h = float(np.clip(rng.lognormal(np.log(0.18), 0.6), 0.05, 0.6))
    w = h * rng.uniform(0.8, 2.5)
    d = h * rng.uniform(0.6, 2.0)
    if shape == "ball":
        w = d = h
    elif shape == "cone":
        h = max(h, 0.2)
        w = d = h * rng.uniform(0.45, 0.6)
    elif shape == "tyre":
        h = max(h, 0.3)
        w = d = h * rng.uniform(0.3, 0.45)
    elif shape == "tyre_flat":
        h = float(np.clip(h, 0.12, 0.25))
        w = d = rng.uniform(0.5, 0.7)
    elif shape == "timber":
        h = min(h, 0.3)
        w, d = rng.uniform(0.8, 2.5), h
    elif shape == "cap":
        h = float(rng.uniform(0.05, 0.08))
        w = d = rng.uniform(0.3, 0.45)
    elif shape == "bin":
        w = d = h * rng.uniform(0.5, 0.9)
    # mostly in the driving corridor, sometimes anywhere on the road
    lateral = rng.normal(0.0, 0.9) if rng.random() < 0.75 else rng.uniform(-road.left_m + 0.3, road.right_m - 0.3)
    lateral = float(np.clip(lateral, -road.left_m + w / 2, road.right_m - w / 2))
    kind = rng.random()
    if kind < 0.15:  # road-coloured: the hardest case for appearance
        color = _tint(rng, road.asphalt, 0.9, 1.2, 0.02)
    elif kind < 0.3:  # dark
        color = tuple([float(rng.uniform(0.03, 0.08))] * 3)
    else:
        color = _tint(rng, palette["obstacle"][rng.integers(len(palette["obstacle"]))], 0.8, 1.15, 0.05)
    yaw = float(rng.uniform(-0.6, 0.6) if shape != "timber" else rng.uniform(-0.5, 0.5))
    return ObstacleSpec(shape=shape, distance_m=_distance(rng), lateral_m=lateral, width_m=float(w), height_m=h,
                        depth_m=float(d), color=color, yaw_rad=yaw, texture=float(rng.uniform(0.1, 0.4)))


def random_scene(rng: np.random.Generator, split: str, style: str = "A") -> SceneSpec:
    """A random street scene for ``split`` ("train" or "test") in render ``style``, deterministic given
    ``rng``'s state. Style A draws from the split's palette; a held-out style only makes test scenes."""
    from services.camera.synth.styles import TRAIN_STYLES, style_generators

    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    sty = style_generators(style)
    if split == "train" and style not in TRAIN_STYLES:
        raise ValueError(f"style {style!r} is held out: it renders test splits only")
    pal = PALETTES[split if style == "A" else sty.palettes[0]]
    u = rng.uniform
    lanes_w = float(rng.choice([5.5, 6.5, 7.0, 8.0, 10.0]))
    right = float(u(1.4, 2.4))
    kind = str(rng.choice(["flat", "crest", "sag"], p=[0.4, 0.3, 0.3]))
    curv = float(u(3e-4, 2e-3)) if kind != "flat" else 0.0
    # the grade after the curve stays below 8 %
    length = float(min(u(30, 90), 0.08 / curv)) if curv else 60.0
    profile = RoadProfileSpec(kind=kind, curvature_per_m=curv, start_m=float(u(5, 40)), length_m=length)
    road = RoadSpec(left_m=lanes_w - right, right_m=right, curb_height_m=float(u(0.06, 0.16)),
                    sidewalk_m=float(u(1.5, 4.0)), curve_per_m=float(u(-1 / 250, 1 / 250)) if rng.random() < 0.4 else 0.0,
                    asphalt=_tint(rng, pal["asphalt"][rng.integers(len(pal["asphalt"]))], 0.9, 1.1, 0.02),
                    grain=float(u(0.2, 0.5)), blotch=float(u(0.05, 0.3)), tracks=float(u(0.0, 0.15)),
                    profile=profile)
    road.lanes = default_lanes(road) if rng.random() < 0.8 else []
    for ln in road.lanes:
        ln.phase_m = float(u(0, 9))
        if rng.random() < 0.2:
            ln.color = (0.85, 0.7, 0.15)
    spec = SceneSpec(seed=int(rng.integers(2**31)), road=road, style=style)
    spec.obstacles = [random_obstacle(rng, split, road, pal) for _ in range(int(rng.choice([0, 1, 1, 2, 2, 3, 4])))]
    spec.markings = _random_markings(rng, road)
    spec.shadows = _random_shadows(rng, road)
    spec.props = _random_props(rng, road)
    spec.walls = _random_walls(rng, road, pal)
    spec.light = sty.draw_light(rng)
    spec.sensor = SensorSpec(exposure=float(u(0.8, 1.3)), right_gain=float(u(0.88, 1.12)),
                             right_offset_dn=float(u(-8, 8)))
    spec.backdrop_m = float(u(250, 600))
    spec.backdrop_height_m = float(u(5, 30))
    for key in ("sidewalk", "grass", "backdrop"):  # style A keeps the defaults
        if key in pal:
            c = _tint(rng, pal[key][rng.integers(len(pal[key]))], 0.9, 1.1, 0.03)
            setattr(spec.road if key != "backdrop" else spec, key, c)
    return spec


def _random_markings(rng: np.random.Generator, road: RoadSpec) -> list[MarkingSpec]:
    u = rng.uniform
    out: list[MarkingSpec] = []
    for _ in range(int(rng.integers(0, 7))):
        kind = str(rng.choice(MARKING_KINDS, p=[0.25, 0.12, 0.12, 0.06, 0.15, 0.15, 0.15]))
        lat = float(u(-road.left_m + 0.5, road.right_m - 0.5))
        dist = float(u(5, 90))
        if kind == "rect":  # small paint blobs the size of an obstacle: the classic false positive
            w, L = u(0.1, 0.8), u(0.1, 1.5)
        elif kind == "text":
            w, L = u(1.2, 2.5), u(2.0, 4.0)
        elif kind == "arrow":
            w, L = u(0.8, 1.4), u(3.0, 5.0)
        elif kind == "zebra":
            w, L = road.left_m + road.right_m - 0.6, u(3.0, 5.0)
            lat = (road.right_m - road.left_m) / 2
        elif kind == "manhole":
            w = L = u(0.55, 0.8)
        elif kind == "patch":
            w, L = u(0.4, 3.0), u(0.4, 4.0)
        else:  # wet
            w, L = u(0.5, 3.0), u(0.5, 5.0)
        color = (0.85, 0.85, 0.82) if rng.random() < 0.8 else (0.85, 0.7, 0.15)
        text = str(rng.choice(["STOP", "BUS", "30", "SLOW", "TAXI", "50"]))
        out.append(MarkingSpec(kind=kind, distance_m=dist, lateral_m=lat, width_m=float(w), length_m=float(L),
                               color=color, yaw_rad=float(u(-0.3, 0.3)) if kind in ("rect", "patch", "wet") else 0.0,
                               text=text))
    return out


def _random_shadows(rng: np.random.Generator, road: RoadSpec) -> list[ShadowSpec]:
    u = rng.uniform
    out = []
    for _ in range(int(rng.integers(0, 5))):
        shape = str(rng.choice(["rect", "ellipse", "blobs"]))
        w, L = (u(0.1, 0.4), u(3, 12)) if shape == "rect" and rng.random() < 0.5 else (u(0.3, 6), u(0.3, 6))
        out.append(ShadowSpec(distance_m=float(u(4, 90)), lateral_m=float(u(-road.left_m, road.right_m)),
                              width_m=float(w), length_m=float(L), shape=shape, darkness=float(u(0.5, 0.95)),
                              yaw_rad=float(u(-1.5, 1.5))))
    return out


def _random_props(rng: np.random.Generator, road: RoadSpec) -> list[PropSpec]:
    u = rng.uniform
    out = []
    for _ in range(int(rng.integers(0, 6))):  # parked cars along either curb
        side = rng.choice([-1, 1])
        lat = (road.right_m - 1.1) if side > 0 else (-road.left_m + 1.1)
        out.append(PropSpec("car", float(u(8, 120)), float(lat), yaw_rad=float(u(-0.05, 0.05)),
                            color=tuple(float(c) for c in rng.uniform(0.05, 0.8, 3))))
    if rng.random() < 0.3:  # an oncoming car in the other lane
        out.append(PropSpec("car", float(u(25, 120)), float(-road.left_m / 2), yaw_rad=float(np.pi + u(-0.05, 0.05)),
                            color=tuple(float(c) for c in rng.uniform(0.05, 0.8, 3))))
    for _ in range(int(rng.integers(0, 5))):
        side = rng.choice([-1, 1])
        on_road = rng.random() < 0.25
        lat = (road.right_m + (-0.6 if on_road else u(0.5, road.sidewalk_m))) if side > 0 else \
            (-road.left_m + (0.6 if on_road else -u(0.5, road.sidewalk_m)))
        out.append(PropSpec("pedestrian", float(u(6, 70)), float(lat), yaw_rad=float(u(-3, 3)),
                            color=tuple(float(c) for c in rng.uniform(0.05, 0.7, 3)), scale=float(u(0.85, 1.1))))
    for _ in range(int(rng.integers(0, 8))):
        side = rng.choice([-1, 1])
        edge = road.right_m if side > 0 else road.left_m
        kind = "pole" if rng.random() < 0.6 else "tree"
        out.append(PropSpec(kind, float(u(5, 150)), float(side * (edge + u(0.3, road.sidewalk_m - 0.3))),
                            color=(0.35, 0.35, 0.35) if kind == "pole" else (0.14, 0.26, 0.09),
                            scale=float(u(0.8, 1.3))))
    return out


def _random_walls(rng: np.random.Generator, road: RoadSpec, pal: dict) -> list[WallSpec]:
    u = rng.uniform
    out = []
    for side, edge in ((-1, road.left_m), (1, road.right_m)):
        front = edge + road.sidewalk_m + u(0.1, 0.5)
        back = front + u(1.0, 8.0)
        z = u(-5, 10)
        while z < 250:
            length = u(8, 60)
            kind = str(rng.choice(WALL_KINDS, p=[0.55, 0.25, 0.2]))
            if rng.random() < 0.15:  # gap: see the ground and the backdrop behind
                z += length
                continue
            if kind == "facade":
                out.append(WallSpec(side, back, z, z + length, float(u(4, 18)), kind,
                                    _tint(rng, pal["facade"][rng.integers(len(pal["facade"]))], 0.85, 1.15, 0.04)))
            elif kind == "hedge":
                out.append(WallSpec(side, front, z, z + length, float(u(0.8, 2.2)), kind,
                                    (float(u(0.08, 0.16)), float(u(0.18, 0.3)), float(u(0.05, 0.1)))))
            else:
                out.append(WallSpec(side, front, z, z + length, float(u(0.9, 1.8)), kind,
                                    tuple([float(u(0.25, 0.6))] * 3)))
            z += length + (u(0.5, 6) if rng.random() < 0.5 else 0.0)
    return out
