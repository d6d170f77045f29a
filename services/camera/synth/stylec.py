"""Style C generators: a second **training** look, so that more rendered frames do not mean more of one look.

A UON trained on style A alone learns style A (models/MODEL_CARD.md, run 4: 300 more style-A
frames raised in-style pixel AP and dropped the held-out style's from 32 to 6 %). Style C gives
the renderer a second family of looks for training. It shares no generator with the held-out
style B (tests/camera/test_styles.py) nor with style A: its noise primitive is ridged value noise
(``1 - |2v - 1|`` per octave, creases instead of blobs), the road is weathered asphalt with a
crack network, tar-sealed joints and bleached wheel paths, the kerbside brick pavers and dirt,
walls vertical boarding, objects painted metal with rust and scratches, the sky clear with low
banded cloud, and the light hard and high-contrast with a coloured haze.

Band limiting follows the rule of :mod:`services.camera.synth.texture` (an octave fades where the
pixel footprint exceeds a quarter of its wavelength), so both views stay consistent for stereo.
"""

from __future__ import annotations

import numpy as np

from services.camera.synth import texture as tx
from services.camera.synth.world import World


def _rgb(c) -> np.ndarray:
    return np.asarray(c, dtype=np.float32)


def ridged2(x, y, footprint, seed: int, finest: float, coarsest: float, gain: float = 0.7) -> np.ndarray:
    """Band-limited ridged noise, zero mean, amplitude ~0.3: sharp creases along the level set v = 0.5."""
    def ridge(lam, k):
        return 1.0 - np.abs(2.0 * tx.value2(x, y, lam, seed + 157 * k) - 1.0)

    return tx.octaves(ridge, np.shape(x), footprint, finest, coarsest, gain) * np.float32(0.9)


def _lines(a, spacing: float, width: float, f) -> np.ndarray:
    """Coverage of thin lines every ``spacing`` m centred on multiples of it (mortar, joints, gaps)."""
    return tx.periodic_coverage(a + width / 2, width, spacing, f)


def road_surface(world: World, p: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weathered asphalt: ridged grain, a crack network, sealed joints, bleached wheel paths; (albedo, wear)."""
    road, seed = world.spec.road, world.spec.seed
    x, z = p[:, 0], p[:, 2]
    s = world.lateral(x, z)
    grain = ridged2(x, z, f, seed + 301, finest=0.005, coarsest=0.12)
    shade = 1.0 + road.grain * 1.5 * grain
    # cracks: the creases of a coarse ridged field, kept only where they are sharp
    crack = np.clip((ridged2(x, z, f, seed + 302, finest=0.05, coarsest=1.5, gain=0.5) - 0.22) * 6.0, 0, 1)
    shade *= 1.0 - 0.35 * crack * (seed % 3 != 0)
    # sealed transverse joints (dark tar bands every 8–15 m) and a bleached path for each wheel
    joint_every = 8.0 + (seed % 8)
    shade *= 1.0 - 0.4 * tx.periodic_coverage(z, 0.08, joint_every, f)
    paths = 0.5 + 0.5 * np.cos(s * (2 * np.pi / 1.75)).astype(np.float32)
    shade *= 1.0 + road.tracks * 0.8 * paths ** 4
    shade += road.blotch * 1.2 * ridged2(x, z, f, seed + 303, finest=0.6, coarsest=10.0)
    wear = ridged2(x, z, f, seed + 304, finest=0.015, coarsest=0.25)
    return _rgb(road.asphalt)[None, :] * np.clip(shade, 0.2, 3)[:, None].astype(np.float32), wear


def raised_surface(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Brick pavers in running bond on the sidewalk, bare dirt with tufts beyond."""
    road, seed = world.spec.road, world.spec.seed
    x, z = p[:, 0], p[:, 2]
    s = world.lateral(x, z)
    beyond = world.beyond_kerb(s)
    row = np.floor(s / 0.1)
    offset = (row % 2) * 0.1  # every other course shifted by half a brick
    brick = tx.value2(np.floor((z + offset) / 0.2) * 0.2, row * 0.1, 0.05, seed + 311)
    mortar = np.maximum(_lines(s, 0.1, 0.012, f), _lines(z + offset, 0.2, 0.012, f))
    walk = _rgb(road.sidewalk)[None, :] * ((0.8 + 0.4 * brick) * (1 - 0.4 * mortar))[:, None]
    dirt = 1 + 1.8 * ridged2(x, z, f, seed + 312, finest=0.01, coarsest=0.8)
    tuft = np.clip((tx.value2(x, z, 0.4, seed + 313) - 0.6) * 4, 0, 1)
    soil = _rgb(road.grass)[None, :] * np.clip(dirt, 0.3, 3)[:, None]
    soil = soil * (1 - tuft[:, None]) + np.array([0.16, 0.22, 0.09], np.float32)[None, :] * tuft[:, None]
    return np.where((beyond < road.sidewalk_m)[:, None], walk, soil).astype(np.float32)


def curb_surface(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Speckled granite kerb stones with dark joints every metre."""
    speck = ridged2(p[:, 0] + p[:, 1], p[:, 2], f, world.spec.seed + 321, finest=0.004, coarsest=0.05)
    joint = _lines(p[:, 2], 1.0, 0.01, f)
    tone = (0.5 + 0.9 * speck) * (1 - 0.5 * joint)
    return (np.array([0.47, 0.47, 0.5], np.float32)[None, :] * np.clip(tone, 0.2, 2)[:, None]).astype(np.float32)


def wall_surface(world: World, sub: np.ndarray, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Every wall kind as vertical boarding: per-board tone, dark gaps, ridged grain along the boards."""
    out = np.zeros((len(p), 3), np.float32)
    y_rel = (p[:, 1] - world.height(p[:, 2]) - world.hc).astype(np.float32)
    for w_idx in np.unique(sub):
        wall = world.spec.walls[int(w_idx)]
        idx = np.flatnonzero(sub == w_idx)
        z, y, fi = p[idx, 2], y_rel[idx], f[idx]
        board = 0.12 + 0.06 * (int(w_idx) % 3)
        tone = 0.7 + 0.6 * tx.value2(np.floor(z / board) * board, np.zeros_like(z), board, world.spec.seed + 331)
        gap = _lines(z, board, 0.015, fi)
        grain = 1 + 0.8 * ridged2(z * 4.0, y * 0.25, fi * 4.0, world.spec.seed + 332 + int(w_idx),
                                  finest=0.02, coarsest=0.5)
        out[idx] = _rgb(wall.color)[None, :] * (tone * (1 - 0.6 * gap) * grain)[:, None]
    return out


def backdrop_surface(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Tree trunks and gaps: noise stretched vertically."""
    g = ridged2(p[:, 0], p[:, 1] * 0.1, f, world.spec.seed + 341, finest=0.6, coarsest=25.0)
    return _rgb(world.spec.backdrop)[None, :] * np.clip(1 + 1.4 * g, 0.3, 3)[:, None]


def object_surface(world: World, i: int, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Painted metal with rust patches and scratches, for obstacles and props alike."""
    m = world.prims[i].material
    u, v = p[:, 0] + 0.6 * p[:, 2], p[:, 1] + 0.4 * p[:, 2]
    rust = np.clip((tx.value2(u, v, 0.09, m.seed + 351) - 0.62) * 5, 0, 1)
    scratch = np.clip((ridged2(u * 3.0, v, f * 3.0, m.seed + 352, finest=0.01, coarsest=0.2) - 0.25) * 5, 0, 1)
    paint = _rgb(m.color)[None, :] * (1 + m.texture * 1.5 * ridged2(u, v, f, m.seed + 353, 0.004, 0.08))[:, None]
    rusty = np.array([0.38, 0.2, 0.1], np.float32)[None, :]
    out = paint * (1 - rust[:, None]) + rusty * rust[:, None]
    out = out * (1 - 0.5 * scratch[:, None]) + np.float32(0.6) * 0.5 * scratch[:, None]
    return np.clip(out, 0.01, 3.0).astype(np.float32)


def sky(world: World, dx, dy, dz) -> np.ndarray:
    """Clear sky (power-law gradient) with low banded cloud near the horizon."""
    light = world.spec.light
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    elev = np.clip(dy / n, 0.0, 1.0).astype(np.float32)
    w = (elev ** 0.5)[:, None]
    base = _rgb(light.sky_horizon)[None, :] * (1 - w) + _rgb(light.sky_top)[None, :] * w
    az = np.arctan2(dx, dz).astype(np.float32)
    band = tx.value2(az * 8.0, elev * 40.0, 1.0, world.spec.seed + 361) * np.exp(-elev * 12.0)
    cloud = np.clip(band * light.clouds * 2.0, 0, 1)[:, None]
    return (base * (1 - cloud) + np.float32(0.85) * cloud).astype(np.float32)


def lighting(world: World, alb, nrm, cos_s, vis, dist) -> np.ndarray:
    """Hard sun with a squared falloff, a hemisphere ambient coloured by the sky, coloured haze."""
    light = world.spec.light
    up = np.clip(nrm[:, 1:2], -1, 1)
    amb = light.ambient * (_rgb(light.ambient_rgb)[None, :] * (0.5 + 0.5 * up) + _rgb(light.sky_horizon)[None, :]
                           * 0.25 * (1 - up))
    sun = _rgb(light.sun_rgb)[None, :] * (light.sun * 1.2 * np.maximum(cos_s, 0) ** 1.5 * vis)[:, None]
    fog = np.exp(-dist / max(light.haze_m, 1.0)).astype(np.float32)[:, None]
    return (alb * (amb + sun) * fog + _rgb(light.sky_horizon)[None, :] * 0.9 * (1 - fog)).astype(np.float32)
