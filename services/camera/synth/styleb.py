"""Style B generators: the held-out style family (never used to make training data).

Everything that gives a rendered frame its look is drawn differently here from style A
(:mod:`services.camera.synth.shade`): the noise primitive (sums of band-limited oriented cosines
instead of lattice value noise), the road surface (concrete slabs with joints and aggregate, or
coloured chip seal), the kerbside (large flags and gravel), walls (horizontal cladding courses),
the backdrop, object surfaces (blotchy camouflage cells), the sky (overcast with streaks, no value
noise clouds) and the lighting (coloured sun and ambient, ground bounce, distance haze).

Band limiting follows the same rule as style A (an octave fades where the pixel footprint exceeds
a quarter of its wavelength), so the two views stay consistent and stereo still works.
"""

from __future__ import annotations

import numpy as np

from services.camera.synth import texture as tx
from services.camera.synth.world import World


def _rgb(c) -> np.ndarray:
    return np.asarray(c, dtype=np.float32)


def _directions(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed & 0x7FFFFFFF)
    ang = rng.uniform(0, np.pi, n)
    return np.stack([np.cos(ang), np.sin(ang), rng.uniform(0, 2 * np.pi, n)], 1)


def cosines2(x, y, footprint, seed: int, finest: float, coarsest: float, per_octave: int = 3) -> np.ndarray:
    """Band-limited sum of oriented cosines, zero mean, amplitude ~0.3 (style B's noise primitive)."""
    out = np.zeros(np.shape(x), np.float32)
    lam, k, total = coarsest, 0, 0.0
    while lam >= finest * 0.999:
        w = tx.band_weight(lam, footprint)
        if np.any(w > 0):
            for cx, cy, ph in _directions(seed * 31 + k, per_octave):
                out += np.cos((x * cx + y * cy) * (2 * np.pi / lam) + ph).astype(np.float32) * w
        total += per_octave
        lam, k = lam / 2.3, k + 1
    return out * np.float32(0.45 / max(total, 1.0) ** 0.5)


def cells(x, y, size: float, seed: int) -> np.ndarray:
    """Per-cell constant in [0, 1) on a square grid of ``size`` m (slabs, flags, camouflage)."""
    ix, iy = np.floor(x / size).astype(np.int64), np.floor(y / size).astype(np.int64)
    h = (ix * 73856093) ^ (iy * 19349663) ^ (seed * 83492791)
    return ((h & 0xFFFF) / 65536.0).astype(np.float32)


def road_surface(world: World, p: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Concrete slabs (joints every 4–6 m, a seam along the lane) or chip seal; (albedo, wear)."""
    road, seed = world.spec.road, world.spec.seed
    x, z = p[:, 0], p[:, 2]
    s = world.lateral(x, z)
    agg = cosines2(x, z, f, seed + 5, finest=0.008, coarsest=0.15)
    wear = cosines2(x, z, f, seed + 6, finest=0.02, coarsest=0.4)
    shade = 1.0 + road.grain * 1.6 * agg
    if seed % 2 == 0:  # concrete: slab tones and dark joints
        slab = 4.0 + (seed % 5) * 0.5
        tone = cells(s + 1000.0, z, slab, seed)
        shade *= 0.85 + 0.3 * tone
        joint = np.maximum(tx.periodic_coverage(z, 0.02, slab, f), tx.periodic_coverage(s + 0.01, 0.02, 3.5, f))
        shade *= 1.0 - 0.45 * joint
    else:  # chip seal: speckle of lighter stones
        speck = np.clip(cosines2(x, z, f, seed + 7, finest=0.006, coarsest=0.03) * 4, 0, 1)
        shade *= 1.0 + 0.5 * speck
    shade += road.blotch * 1.5 * cosines2(x, z, f, seed + 8, finest=0.5, coarsest=8.0)
    return _rgb(road.asphalt)[None, :] * np.clip(shade, 0.2, 3)[:, None].astype(np.float32), wear


def raised_surface(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Large flags on the sidewalk, gravel beyond."""
    road, seed = world.spec.road, world.spec.seed
    x, z = p[:, 0], p[:, 2]
    s = world.lateral(x, z)
    beyond = world.beyond_kerb(s)
    flags = 0.8 + 0.4 * cells(s, z, 0.9, seed + 3)
    flags *= 1 - 0.5 * np.maximum(tx.periodic_coverage(s, 0.02, 0.9, f), tx.periodic_coverage(z, 0.02, 0.9, f))
    walk = _rgb(road.sidewalk)[None, :] * flags[:, None]
    grav = _rgb(road.grass)[None, :] * (1 + 2.0 * cosines2(x, z, f, seed + 4, finest=0.01, coarsest=0.3))[:, None]
    return np.where((beyond < road.sidewalk_m)[:, None], walk, np.clip(grav, 0, 1)).astype(np.float32)


def curb_surface(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Painted kerb stones (alternating light and dark blocks)."""
    blocks = tx.periodic_coverage(p[:, 2], 1.0, 2.0, f)
    return (np.array([0.62, 0.6, 0.55], np.float32)[None, :] * (0.55 + 0.45 * blocks)[:, None]).astype(np.float32)


def wall_surface(world: World, sub: np.ndarray, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Every wall kind as horizontal cladding courses with per-panel tone."""
    out = np.zeros((len(p), 3), np.float32)
    y_rel = (p[:, 1] - world.height(p[:, 2]) - world.hc).astype(np.float32)
    for w_idx in np.unique(sub):
        wall = world.spec.walls[int(w_idx)]
        idx = np.flatnonzero(sub == w_idx)
        z, y, fi = p[idx, 2], y_rel[idx], f[idx]
        course = 0.25 + 0.5 * (int(w_idx) % 3) * 0.25
        panel = 0.75 + 0.5 * cells(z, y, 1.7, world.spec.seed + int(w_idx))
        seam = 1 - 0.5 * tx.periodic_coverage(y, 0.03, course, fi)
        grain = 1 + cosines2(z, y, fi, world.spec.seed + 13 * int(w_idx), finest=0.02, coarsest=0.6)
        out[idx] = _rgb(wall.color)[None, :] * (panel * seam * grain)[:, None]
    return out


def backdrop_surface(world: World, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    g = cosines2(p[:, 0], p[:, 1], f, world.spec.seed + 41, finest=0.5, coarsest=30.0)
    return _rgb(world.spec.backdrop)[None, :] * np.clip(1 + 1.2 * g, 0.3, 3)[:, None]


def object_surface(world: World, i: int, p: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Camouflage: blotchy cells of two tones plus cosine grain, for obstacles and props alike."""
    m = world.prims[i].material
    blot = cells(p[:, 0] + p[:, 1] * 0.7, p[:, 2] + p[:, 1] * 0.3, 0.07, m.seed)
    grain = cosines2(p[:, 0] + p[:, 2], p[:, 1], f, m.seed + 1, finest=0.004, coarsest=0.1)
    shade = (0.75 + 0.5 * (blot > 0.5)) * (1 + m.texture * 2.0 * grain)
    return _rgb(m.color)[None, :] * np.clip(shade, 0.05, 3.0)[:, None].astype(np.float32)


def sky(world: World, dx, dy, dz) -> np.ndarray:
    """Overcast: exponential brightening towards the horizon with faint cirrus streaks."""
    light = world.spec.light
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    elev = np.clip(dy / n, 0.0, 1.0).astype(np.float32)[:, None]
    w = 1.0 - np.exp(-elev * 6.0)
    base = _rgb(light.sky_horizon)[None, :] * (1 - w) + _rgb(light.sky_top)[None, :] * w
    streak = 0.5 + 0.5 * np.cos((dx / np.maximum(dy, 0.05)) * 3.0 + world.spec.seed % 7).astype(np.float32)
    return (base * (1 + light.clouds * 0.15 * streak[:, None])).astype(np.float32)


def lighting(world: World, alb, nrm, cos_s, vis, dist) -> np.ndarray:
    """Coloured sun and sky light, a ground bounce for surfaces facing down, distance haze."""
    light = world.spec.light
    up = nrm[:, 1:2]
    amb = _rgb(light.ambient_rgb)[None, :] * light.ambient * (0.55 + 0.45 * up) + 0.08 * np.clip(-up, 0, 1)
    rad = alb * (amb + _rgb(light.sun_rgb)[None, :] * (light.sun * cos_s * vis)[:, None])
    fog = np.exp(-dist / max(light.haze_m, 1.0)).astype(np.float32)[:, None]
    return (rad * fog + _rgb(light.sky_horizon)[None, :] * (1 - fog)).astype(np.float32)
