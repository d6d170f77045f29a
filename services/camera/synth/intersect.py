"""Exact ray–surface intersections, vectorised over rays.

A ray is ``P(t) = o + t·d`` in the road frame (x right, y up, z forward) with ``d`` the camera ray
whose camera-z component is 1, so the parameter ``t`` of a hit *is* its camera depth Z (m) and the
disparity of the hit is fx·B/t. Every function returns ``t`` (inf = miss) and, for objects, the
outward normal in the road frame. Arrays are float64 of any common shape.
"""

from __future__ import annotations

import numpy as np

EPS_T = 1e-3  # ignore hits closer than 1 mm (shadow rays start on a surface)


def quadratic_roots(A, B, C):
    """Both real roots of A·t² + B·t + C = 0 (nan where none); stable also for A -> 0.

    For A == 0 the linear root -C/B comes back first and the second root is inf.
    """
    A = np.asarray(A, dtype=np.float64)
    disc = B * B - 4.0 * A * C
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (B + np.where(B >= 0, sq, -sq))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(q != 0, C / q, np.where(A != 0, 0.0, np.nan))
        r2 = np.where(A != 0, q / A, np.inf)
    return np.where(ok, r1, np.nan), np.where(ok, r2, np.nan)


def nearest_valid(roots, valid_fn):
    """Smallest root > EPS_T for which ``valid_fn(t)`` holds; inf where none."""
    best = None
    for r in roots:
        good = np.isfinite(r) & (r > EPS_T)
        rr = np.where(good, r, 1.0)
        good &= valid_fn(rr)
        cand = np.where(good, r, np.inf)
        best = cand if best is None else np.minimum(best, cand)
    return best


def box(o, d, half):
    """Axis-aligned box [-half, half] (local frame). o, d: (..., 3). Returns t, normal (..., 3)."""
    half = np.asarray(half, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(d == 0, 1e-300, d)
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    t_near = tmin.max(axis=-1)
    t_far = tmax.min(axis=-1)
    axis = tmin.argmax(axis=-1)
    hit = (t_near <= t_far) & (t_near > EPS_T)
    t = np.where(hit, t_near, np.inf)
    normal = np.zeros(o.shape, dtype=np.float64)
    sign = -np.sign(np.take_along_axis(d, axis[..., None], -1))[..., 0]
    np.put_along_axis(normal, axis[..., None], sign[..., None], -1)
    return t, normal


def cylinder(o, d, radius, half_height):
    """Closed cylinder around the local y axis, |y| <= half_height. Returns t, normal."""
    ox, oy, oz = o[..., 0], o[..., 1], o[..., 2]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    A = dx * dx + dz * dz
    B = 2 * (ox * dx + oz * dz)
    C = ox * ox + oz * oz - radius * radius
    r1, r2 = quadratic_roots(A, B, C)
    t_side = nearest_valid((r1, r2), lambda t: np.abs(oy + t * dy) <= half_height)
    t_cap = np.full(ox.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for yc in (-half_height, half_height):
            t = (yc - oy) / dy
            px, pz = ox + t * dx, oz + t * dz
            good = np.isfinite(t) & (t > EPS_T) & (px * px + pz * pz <= radius * radius)
            t_cap = np.minimum(t_cap, np.where(good, t, np.inf))
    t = np.minimum(t_side, t_cap)
    p = o + np.where(np.isfinite(t), t, 0.0)[..., None] * d
    side = t_side <= t_cap
    normal = np.where(side[..., None], np.stack([p[..., 0], np.zeros_like(ox), p[..., 2]], -1) / radius,
                      np.stack([np.zeros_like(ox), np.sign(p[..., 1]), np.zeros_like(ox)], -1))
    return t, normal


def sphere(o, d, radius):
    A = (d * d).sum(-1)
    B = 2 * (o * d).sum(-1)
    C = (o * o).sum(-1) - radius * radius
    r1, r2 = quadratic_roots(A, B, C)
    t = nearest_valid((r1, r2), lambda t: np.ones(np.shape(t), bool))
    p = o + np.where(np.isfinite(t), t, 0.0)[..., None] * d
    return t, p / radius


def cone(o, d, radius, half_height):
    """Cone around local y: base radius at y = -half_height, apex at +half_height, with base disc."""
    ox, oy, oz = o[..., 0], o[..., 1], o[..., 2]
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    k = radius / (2 * half_height)  # radius shrinks by k per metre of height
    # x² + z² = k²·(h - y)², h = apex height
    hy = half_height - oy
    A = dx * dx + dz * dz - k * k * dy * dy
    B = 2 * (ox * dx + oz * dz + k * k * hy * dy)
    C = ox * ox + oz * oz - k * k * hy * hy
    r1, r2 = quadratic_roots(A, B, C)
    t_side = nearest_valid((r1, r2), lambda t: np.abs(oy + t * dy) <= half_height)
    with np.errstate(divide="ignore", invalid="ignore"):
        tb = (-half_height - oy) / dy
    px, pz = ox + tb * dx, oz + tb * dz
    t_base = np.where(np.isfinite(tb) & (tb > EPS_T) & (px * px + pz * pz <= radius * radius), tb, np.inf)
    t = np.minimum(t_side, t_base)
    p = o + np.where(np.isfinite(t), t, 0.0)[..., None] * d
    rho = np.sqrt(p[..., 0] ** 2 + p[..., 2] ** 2) + 1e-12
    n_side = np.stack([p[..., 0] / rho, np.full(rho.shape, k), p[..., 2] / rho], -1) / np.sqrt(1 + k * k)
    n_base = np.stack([np.zeros_like(rho), -np.ones_like(rho), np.zeros_like(rho)], -1)
    return t, np.where((t_side <= t_base)[..., None], n_side, n_base)
