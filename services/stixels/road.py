"""Road profile from the disparity map: v-disparity modes and a robust piecewise-linear fit.

The Stixel World needs the road's expected disparity per image row. The camera model gives a flat
road (:func:`services.common.geometry.road_disparity`); real roads crest and sag and the rig pitches,
so the profile is measured per frame:

1. a v-disparity histogram (per image row, counts of the valid disparities in ``road_bin_px`` bins);
2. per row below the horizon, the histogram's mode inside a window around the camera's flat road
   (so a wall or a car filling a row is not taken for the road), refined to sub-bin precision;
3. a piecewise-linear function of the row fitted to the modes with Huber weights (IRLS), each knot
   pulled gently towards the flat road so rows without samples stay sensible;
4. above the fitted profile's horizon (where it reaches 0) there is no road.
"""

from __future__ import annotations

import numba
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import road_disparity
from services.stixels.config import StixelWorldConfig


@numba.njit(cache=True)
def _v_disparity(disparity, bin_px, nbins):
    h, w = disparity.shape
    counts = np.zeros((h, nbins), np.float32)
    for v in range(h):
        for u in range(w):
            d = disparity[v, u]
            if d > 0.0 and d < np.inf:
                b = int(d / bin_px)
                if b < nbins:
                    counts[v, b] += 1.0
    return counts


def v_disparity(disparity: np.ndarray, bin_px: float, max_disparity_px: float) -> np.ndarray:
    """(H, W) disparity px (0 / non-finite invalid) → (H, nbins) float32 counts per row and bin.

    Bin ``b`` holds disparities in ``[b·bin_px, (b+1)·bin_px)``; ``nbins = ceil(max / bin_px)``.

    Example:
        >>> d = np.array([[1.2, 1.3, 0.0], [2.6, 2.6, 2.9]], np.float32)
        >>> v_disparity(d, 1.0, 4.0).tolist()
        [[0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 3.0, 0.0]]
    """
    d = _check_disparity(disparity)
    nbins = int(np.ceil(max_disparity_px / bin_px))
    return _v_disparity(d, float(bin_px), nbins)


def _check_disparity(disparity: np.ndarray) -> np.ndarray:
    d = np.asarray(disparity)
    if d.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got shape {d.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"disparity must be float pixels, got {d.dtype}")
    return np.ascontiguousarray(d, dtype=np.float32)


def road_samples(counts: np.ndarray, flat: np.ndarray, cfg: StixelWorldConfig, width: int):
    """Per-row road disparity samples from a v-disparity histogram.

    Args:
        counts: (H, nbins) v-disparity counts, bins of ``cfg.road_bin_px``.
        flat: (H,) the camera's flat-road disparity per row (<= 0 above its horizon).
        width: image width (px); a mode needs ``cfg.road_min_votes · width`` votes.

    Returns:
        (rows, disparities px, weights) of the rows that yielded a sample.
    """
    h, nbins = counts.shape
    b = cfg.road_bin_px
    rows = np.nonzero(flat > 2.0 * b)[0]
    if len(rows) == 0:
        return np.zeros(0, int), np.zeros(0), np.zeros(0)
    half = flat[rows] * cfg.road_window_rel + cfg.road_window_px
    lo = np.clip(np.floor((flat[rows] - half) / b), 0, nbins - 1).astype(int)
    hi = np.clip(np.ceil((flat[rows] + half) / b), 0, nbins - 1).astype(int)
    bins = np.arange(nbins)[None, :]
    sub = np.where((bins >= lo[:, None]) & (bins <= hi[:, None]), counts[rows], -1.0)
    # Along the ray of a row, every visible surface above the road plane (sidewalk, object, wall) is
    # nearer than the road, so the road is the *lowest* significant peak in the window, not the
    # highest (a raised sidewalk can outnumber the road's pixels in a row). Peaks are local maxima of
    # the histogram whose three-bin sum reaches the vote threshold (smoothing would merge the road
    # with a sidewalk two bins away); rows without one fall back to the smoothed histogram's mode.
    raw = sub.clip(0, None)
    padded = np.pad(raw, ((0, 0), (1, 1)))
    tri = padded[:, :-2] + padded[:, 1:-1] + padded[:, 2:]
    smooth = np.where(sub >= 0, tri + padded[:, 1:-1], -1.0)
    peak = (sub > 0) & (raw >= padded[:, :-2]) & (raw > padded[:, 2:])
    need = cfg.road_min_votes * width
    cand = peak & (tri >= need)
    has = cand.any(axis=1)
    mode = np.where(has, np.argmax(cand, axis=1), np.argmax(smooth, axis=1))
    idx = np.arange(len(rows))[:, None]
    w3 = padded[idx, mode[:, None] + np.array([0, 1, 2])[None, :]]
    votes = w3.sum(1)
    centres = (mode[:, None] + np.array([-1, 0, 1])[None, :] + 0.5) * b
    disp = (w3 * centres).sum(1) / np.maximum(votes, 1e-9)
    ok = votes >= cfg.road_min_votes * width
    return rows[ok], disp[ok], votes[ok]


def _hat_basis(v: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """(len v, len knots) linear-interpolation weights of rows ``v`` on ``knots`` (clamped)."""
    k = len(knots)
    if k == 1:
        return np.ones((len(v), 1))
    vv = np.clip(v, knots[0], knots[-1])
    j = np.clip(np.searchsorted(knots, vv, side="right") - 1, 0, k - 2)
    t = (vv - knots[j]) / (knots[j + 1] - knots[j])
    a = np.zeros((len(v), k))
    a[np.arange(len(v)), j] = 1.0 - t
    a[np.arange(len(v)), j + 1] = t
    return a


def _knot_rows(flat: np.ndarray, v_top: int, v_bot: int, nk: int) -> np.ndarray:
    """``nk`` rows from ``v_top`` to ``v_bot`` at geometrically spaced flat-road disparities.

    Equal steps in log disparity are equal steps in log distance: a crest 40 m ahead bends the
    profile within a few rows near the horizon, which evenly spaced rows would blur into one piece.
    """
    d0, d1 = max(flat[v_top], 1e-3), max(flat[v_bot], 2e-3)
    if nk == 1 or d1 <= d0:
        return np.linspace(v_top, v_bot, nk)
    targets = np.geomspace(d0, d1, nk)
    rows = np.arange(v_top, v_bot + 1)
    knots = np.interp(targets, flat[rows], rows.astype(float))
    knots[0], knots[-1] = v_top, v_bot
    # keep knots strictly increasing (at least two rows apart)
    for i in range(1, nk):
        knots[i] = max(knots[i], knots[i - 1] + 2.0)
    return knots


def fit_profile(rows: np.ndarray, disp: np.ndarray, weights: np.ndarray, flat: np.ndarray,
                cfg: StixelWorldConfig, iterations: int = 8) -> np.ndarray:
    """Robust piecewise-linear road disparity per row from samples; 0 above its horizon.

    Knots are spread evenly over the sampled rows; the fit is extended below the last knot with the
    lowest piece and above the first with the highest piece until it reaches 0.
    """
    h = len(flat)
    v_top, v_bot = int(rows.min()), int(rows.max())
    nk = max(1, min(cfg.road_knots, (v_bot - v_top) // 8)) + 1
    knots = _knot_rows(flat, v_top, v_bot, nk)
    a = _hat_basis(rows.astype(float), knots)
    w_data = weights / weights.mean()
    prior = np.interp(knots, np.arange(h), flat)
    lam = np.sqrt(cfg.road_prior_weight)
    x = prior.copy()
    for it in range(iterations):
        r = np.abs(a @ x - disp)
        if it < iterations // 2:
            # Huber first (convex: finds the basin), then Tukey's biweight (rejects walls outright)
            rw = np.minimum(1.0, cfg.road_huber_px / np.maximum(r, 1e-9))
        else:
            c = 4.0 * cfg.road_huber_px
            rw = np.where(r < c, (1.0 - (r / c) ** 2) ** 2, 0.0)
        sw = np.sqrt(w_data * rw)
        lhs = np.vstack([a * sw[:, None], lam * np.eye(nk)])
        rhs = np.concatenate([disp * sw, lam * prior])
        x = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    v = np.arange(h, dtype=float)
    a_full = _hat_basis(v, knots) @ x
    out = a_full
    if nk >= 2:
        slope_top = (x[1] - x[0]) / (knots[1] - knots[0])
        slope_bot = (x[-1] - x[-2]) / (knots[-1] - knots[-2])
        out = np.where(v < knots[0], x[0] + slope_top * (v - knots[0]), a_full)
        out = np.where(v > knots[-1], x[-1] + slope_bot * (v - knots[-1]), out)
    else:
        # one knot: a level offset of the flat road
        out = flat + (x[0] - prior[0])
    out = np.where(out > 0, out, 0.0)
    # the road cannot reappear above its horizon: zero everything above the lowest non-positive row
    dead = np.nonzero(out <= 0)[0]
    if len(dead):
        below = dead[dead < v_bot]
        if len(below):
            out[: below.max() + 1] = 0.0
    return out.astype(np.float32)


def estimate_road(disparity: np.ndarray, camera: CameraModel,
                  cfg: StixelWorldConfig | None = None) -> tuple[np.ndarray, bool]:
    """Expected road disparity per row, estimated from the disparity map.

    Args:
        disparity: (H, W) float disparity px, 0 or non-finite = invalid.
        camera: the rig at this resolution (``camera.width == W``).

    Returns:
        ((H,) float32 road disparity px, 0 above the road's horizon; True when fitted to the data,
        False when too few rows carried a road sample and the camera's flat road is returned).
    """
    cfg = cfg or StixelWorldConfig()
    d = _check_disparity(disparity)
    h, w = d.shape
    if abs(camera.width - w) > 1:
        raise ValueError(f"camera width {camera.width} != disparity width {w}; pass camera.scaled({w})")
    flat = np.asarray(road_disparity(np.arange(h, dtype=float), camera), dtype=float)
    counts = _v_disparity(d, float(cfg.road_bin_px), int(np.ceil(cfg.max_disparity_px / cfg.road_bin_px)))
    rows, disp, votes = road_samples(counts, flat, cfg, w)
    if len(rows) < cfg.min_road_rows:
        return np.where(flat > 0, flat, 0.0).astype(np.float32), False
    return fit_profile(rows, disp, votes, flat, cfg), True


def road_profile(disparity: np.ndarray, camera: CameraModel, cfg: StixelWorldConfig | None = None) -> np.ndarray:
    """(H,) float32 expected road disparity per row (px, 0 above the horizon); see :func:`estimate_road`."""
    return estimate_road(disparity, camera, cfg)[0]
