"""Style families of the renderer: which generators give a frame its look.

A style names one generator for every appearance slot (road surface, kerbside, kerb, walls,
backdrop, object surfaces, sky, lighting, the draw of the light, the colour palettes). Style A
makes the training data (palette ``train``) and the in-style test split (palette ``test``);
style C is a second training family (palette ``C``, :mod:`services.camera.synth.stylec`) so that
training sees more than one look; style B is the **held-out family**: it shares no generator and no palette colour with style A,
renders only test splits (``lostcargo synth --style B --split test``) and training refuses its
frames (:func:`check_trainable`). Its figures are the project's measure of generalisation.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Callable

import numpy as np

from services.camera.synth import shade, styleb, stylec

TRAIN_STYLES = ("A", "C")  # the only styles training data may come from
HELD_OUT_STYLES = ("B",)


@dataclass(frozen=True)
class Style:
    name: str
    road: Callable  # (world, p, f) -> (albedo (N, 3), paint wear (N,))
    raised: Callable  # (world, p, f) -> (N, 3) sidewalk / verge
    curb: Callable
    wall: Callable  # (world, sub, p, f) -> (N, 3)
    backdrop: Callable
    object: Callable  # (world, prim index, p, f) -> (N, 3)
    sky: Callable  # (world, dx, dy, dz) -> (N, 3)
    lighting: Callable  # (world, albedo, normals, cos_sun, visibility, distance) -> (N, 3) radiance
    draw_light: Callable  # (rng) -> LightSpec
    palettes: tuple[str, ...]  # keys of scene.PALETTES this style draws colours from

    def generators(self) -> dict[str, Callable]:
        """Every generator of this style by slot (what the held-out test compares)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if callable(getattr(self, f.name))}


def _light_a(rng: np.random.Generator):
    from services.camera.synth.scene import LightSpec

    u = rng.uniform
    return LightSpec(sun_elevation_rad=float(u(0.25, 1.2)), sun_azimuth_rad=float(u(-2.5, 2.5)),
                     sun=float(u(0.3, 0.9)), ambient=float(u(0.3, 0.6)), clouds=float(u(0, 0.6)))


def _light_b(rng: np.random.Generator):
    """Low or veiled sun with a coloured cast (dawn, dusk, sodium-lit haze, cold overcast)."""
    from services.camera.synth.scene import LightSpec

    u = rng.uniform
    warm = rng.random() < 0.5
    sun_rgb = (1.0, float(u(0.7, 0.85)), float(u(0.45, 0.65))) if warm else (float(u(0.75, 0.9)), float(u(0.88, 0.97)), 1.0)
    amb_rgb = (float(u(0.8, 0.95)), float(u(0.85, 0.95)), 1.0) if warm else (1.0, float(u(0.92, 1.0)), float(u(0.85, 0.95)))
    top = (float(u(0.25, 0.5)), float(u(0.3, 0.5)), float(u(0.45, 0.7)))
    hor = (float(u(0.75, 0.95)), float(u(0.6, 0.8)), float(u(0.5, 0.7))) if warm else (float(u(0.7, 0.8)),) * 3
    return LightSpec(sun_elevation_rad=float(u(0.08, 0.3)), sun_azimuth_rad=float(u(-3.0, 3.0)), sun=float(u(0.2, 1.1)),
                     ambient=float(u(0.25, 0.7)), sky_top=top, sky_horizon=hor, clouds=float(u(0.2, 1.0)),
                     sun_rgb=sun_rgb, ambient_rgb=amb_rgb, haze_m=float(u(150, 900)))


def _light_c(rng: np.random.Generator):
    """Hard, high-contrast sun at any height, a faint tint, a thin coloured haze."""
    from services.camera.synth.scene import LightSpec

    u = rng.uniform
    tint = rng.uniform(0.9, 1.0, 3)
    top = (float(u(0.15, 0.35)), float(u(0.35, 0.55)), float(u(0.75, 1.0)))
    hor = (float(u(0.8, 1.0)), float(u(0.82, 0.98)), float(u(0.78, 0.95)))
    return LightSpec(sun_elevation_rad=float(u(0.15, 1.4)), sun_azimuth_rad=float(u(-3.0, 3.0)), sun=float(u(0.6, 1.3)),
                     ambient=float(u(0.12, 0.4)), sky_top=top, sky_horizon=hor, clouds=float(u(0.0, 0.8)),
                     sun_rgb=tuple(float(t) for t in tint), ambient_rgb=tuple(float(t) for t in tint[::-1]),
                     haze_m=float(u(400, 4000)))


STYLES: dict[str, Style] = {
    "A": Style("A", shade.asphalt_albedo, shade.raised_albedo, shade.curb_albedo, shade.wall_albedo,
               shade.backdrop_albedo, shade.prim_albedo, shade.sky_radiance, shade.lambert, _light_a,
               ("train", "test")),
    "B": Style("B", styleb.road_surface, styleb.raised_surface, styleb.curb_surface, styleb.wall_surface,
               styleb.backdrop_surface, styleb.object_surface, styleb.sky, styleb.lighting, _light_b, ("B",)),
    "C": Style("C", stylec.road_surface, stylec.raised_surface, stylec.curb_surface, stylec.wall_surface,
               stylec.backdrop_surface, stylec.object_surface, stylec.sky, stylec.lighting, _light_c, ("C",)),
}


def style_generators(name: str) -> Style:
    """The :class:`Style` called ``name``; a clear error for an unknown one."""
    try:
        return STYLES[name]
    except KeyError:
        raise ValueError(f"unknown render style {name!r}; known: {sorted(STYLES)}") from None


def scene_prefix(style: str) -> str:
    """Scene-name prefix of rendered frames (``synth`` for style A, ``synthB`` for B, ...)."""
    style_generators(style)
    return "synth" if style == "A" else f"synth{style}"


def style_of_scene(scene: str) -> str | None:
    """The style a rendered scene name says it was made with; None for frames not rendered here."""
    head = scene.split("_", 1)[0]
    if not head.startswith("synth"):
        return None
    return head[len("synth"):] or "A"


def check_trainable(scene: str) -> None:
    """Refuse a frame of a held-out style family (they exist to measure generalisation)."""
    style = style_of_scene(scene)
    if style is not None and style not in TRAIN_STYLES:
        raise ValueError(f"frame of scene {scene!r} is rendered in the held-out style {style!r}; "
                         f"training may only use styles {TRAIN_STYLES}")
