"""Procedural textures evaluated at world coordinates (so both cameras see the same surface).

Every function takes flat float arrays of world coordinates in metres and returns values per point.
Band limiting: an octave of wavelength λ is faded out where the pixel footprint ``f`` (m) exceeds
λ/4 and gone at λ/2, which is what a pixel integrating the surface would see; without it far
texture aliases differently in the two views and the stereo pair stops being consistent.
"""

from __future__ import annotations

import numpy as np

_M1 = np.uint32(0x8DA6B343)
_M2 = np.uint32(0xD8163841)
_M4 = np.uint32(0x5BD1E995)


def _hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray | None, seed: int) -> np.ndarray:
    """Integer lattice coordinates -> uniform float32 in [0, 1)."""
    h = ix.astype(np.uint32) * _M1 ^ iy.astype(np.uint32) * _M2 ^ np.uint32((seed * 0xCB1AB31F) & 0xFFFFFFFF)
    if iz is not None:
        h ^= iz.astype(np.uint32) * _M4
    h ^= h >> np.uint32(15)
    h *= _M4
    h ^= h >> np.uint32(13)
    h *= _M1
    h ^= h >> np.uint32(16)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def _fade(f: np.ndarray) -> np.ndarray:
    return f * f * (3.0 - 2.0 * f)


def value2(x: np.ndarray, y: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1) with lattice spacing ``scale`` (m)."""
    gx, gy = x / scale, y / scale
    ix, iy = np.floor(gx), np.floor(gy)
    fx, fy = _fade((gx - ix).astype(np.float32)), _fade((gy - iy).astype(np.float32))
    ix, iy = ix.astype(np.int64), iy.astype(np.int64)
    a = _hash(ix, iy, None, seed)
    b = _hash(ix + 1, iy, None, seed)
    c = _hash(ix, iy + 1, None, seed)
    d = _hash(ix + 1, iy + 1, None, seed)
    top = a + (b - a) * fx
    return top + ((c + (d - c) * fx) - top) * fy


def value3(x: np.ndarray, y: np.ndarray, z: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth 3-D value noise in [0, 1) with lattice spacing ``scale`` (m)."""
    g = [v / scale for v in (x, y, z)]
    i = [np.floor(v) for v in g]
    f = [_fade((v - iv).astype(np.float32)) for v, iv in zip(g, i)]
    ix, iy, iz = (v.astype(np.int64) for v in i)
    out = None
    for dz in (0, 1):
        plane = None
        for dy in (0, 1):
            a = _hash(ix, iy + dy, iz + dz, seed)
            b = _hash(ix + 1, iy + dy, iz + dz, seed)
            row = a + (b - a) * f[0]
            plane = row if plane is None else plane + (row - plane) * f[1]
        out = plane if out is None else out + (plane - out) * f[2]
    return out


def band_weight(wavelength: float, footprint: np.ndarray) -> np.ndarray:
    """1 where the wavelength spans >= 4 footprints, 0 below 2, linear in between."""
    return np.clip(wavelength / (2.0 * footprint) - 1.0, 0.0, 1.0).astype(np.float32)


def octaves(noise, shape, footprint, finest: float, coarsest: float, gain: float) -> np.ndarray:
    """Sum of ``noise(wavelength, octave) - 0.5`` over octaves coarsest … finest (m), each weighted
    by how well the pixel footprint resolves it, normalised to a roughly unit-less amplitude."""
    out = np.zeros(shape, np.float32)
    lam, amp, k = coarsest, 1.0, 0
    total = 0.0
    while lam >= finest * 0.999:
        w = band_weight(lam, footprint)
        if np.any(w > 0):
            out += (noise(lam, k) - 0.5) * (amp * w)
        total += amp
        lam, amp, k = lam / 2, amp * gain, k + 1
    return out / np.float32(max(total, 1e-6) ** 0.5)


def fbm2(x, y, footprint, seed: int, finest: float = 0.01, coarsest: float = 2.0, gain: float = 0.8) -> np.ndarray:
    """Band-limited fractal noise, zero mean, roughly unit-less amplitude ~0.3, over octaves finest..coarsest (m)."""
    return octaves(lambda lam, k: value2(x, y, lam, seed + 101 * k), np.shape(x), footprint, finest, coarsest, gain)


def fbm3(x, y, z, footprint, seed: int, finest: float = 0.01, coarsest: float = 0.5, gain: float = 0.8) -> np.ndarray:
    """3-D variant of :func:`fbm2` (object surfaces)."""
    return octaves(lambda lam, k: value3(x, y, z, lam, seed + 131 * k), np.shape(x), footprint, finest, coarsest,
                    gain)


def box_coverage(a: np.ndarray, half: float, footprint: np.ndarray) -> np.ndarray:
    """Fraction of the interval [a − f/2, a + f/2] inside [−half, half] (box-filtered edge)."""
    f = np.maximum(footprint, 1e-6)
    lo = np.maximum(a - f / 2, -half)
    hi = np.minimum(a + f / 2, half)
    return np.clip((hi - lo) / f, 0.0, 1.0).astype(np.float32)


def periodic_coverage(z: np.ndarray, on: float, period: float, footprint: np.ndarray) -> np.ndarray:
    """Box-filtered square wave: 1 on [k·period, k·period + on), averaged over a footprint."""

    def cum(t):  # integral of the wave from 0 to t
        k = np.floor(t / period)
        return k * on + np.minimum(t - k * period, on)

    f = np.maximum(footprint, 1e-6)
    return np.clip((cum(z + f / 2) - cum(z - f / 2)) / f, 0.0, 1.0).astype(np.float32)
