"""Road profile from the disparity map: v-disparity modes and a robust piecewise-linear fit.

The Stixel World needs the road's expected disparity per image row. The camera model gives a flat
road (:func:`services.common.geometry.road_disparity`); real roads crest and sag and the rig pitches,
so the profile is measured per frame:

1. a v-disparity histogram (per image row, counts of the valid disparities in ``road_bin_px`` bins);
2. row by row from the bottom up, the lowest significant peak of the row's histogram inside a
   window around a prediction (the camera's flat road first, then the track of the samples below),
   refined to sub-bin precision;
3. a piecewise-linear function of the row fitted to the modes with Huber weights (IRLS), each knot
   pulled gently towards the flat road so rows without samples stay sensible;
4. above the fitted profile's horizon (where it reaches 0) there is no road.
"""

from __future__ import annotations

import numba
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import road_disparity, road_slant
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


@numba.njit(cache=True)
def _track(counts, flat, slant, bin_px, rel, win_px, need, history):
    """Road samples row by row from the bottom up; see :func:`road_samples`."""
    h, nb = counts.shape
    rows = np.empty(h, np.int64)
    disp = np.empty(h)
    votes = np.empty(h)
    m = 0
    for v in range(h - 1, -1, -1):
        if m >= 3:
            # predict from a line through the last samples, its slope kept near the camera's slant
            i0 = max(0, m - history)
            sw = 0.0
            sv = 0.0
            sd = 0.0
            for i in range(i0, m):
                sw += 1.0
                sv += rows[i]
                sd += disp[i]
            mv, md = sv / sw, sd / sw
            num = 0.0
            den = 0.0
            for i in range(i0, m):
                num += (rows[i] - mv) * (disp[i] - md)
                den += (rows[i] - mv) ** 2
            slope = num / den if den > 0 else slant
            slope = min(max(slope, 0.5 * slant), 1.5 * slant)
            pred = md + slope * (v - mv)
        else:
            pred = flat[v]
        if pred <= 2.0 * bin_px:
            if m >= 3 or v < h // 2:
                break  # the road's horizon
            continue
        half = rel * pred + win_px
        lo = max(int((pred - half) / bin_px), 1)
        hi = min(int((pred + half) / bin_px) + 1, nb - 2)
        best = -1
        for b in range(lo, hi + 1):
            c = counts[v, b]
            if c > 0 and c >= counts[v, b - 1] and c >= counts[v, b + 1]:
                if counts[v, b - 1] + c + counts[v, b + 1] >= need:
                    best = b
                    break
        if best < 0:
            continue
        w0, w1, w2 = counts[v, best - 1], counts[v, best], counts[v, best + 1]
        tot = w0 + w1 + w2
        rows[m] = v
        disp[m] = (w0 * (best - 0.5) + w1 * (best + 0.5) + w2 * (best + 1.5)) * bin_px / tot
        votes[m] = tot
        m += 1
    return rows[:m][::-1].copy(), disp[:m][::-1].copy(), votes[:m][::-1].copy()


def road_samples(counts: np.ndarray, flat: np.ndarray, cfg: StixelWorldConfig, width: int,
                 slant: float | None = None):
    """Per-row road disparity samples from a v-disparity histogram, tracked from the bottom up.

    Along the ray of a row, every visible surface above the road plane (sidewalk, object, wall) is
    nearer than the road, so the road is the *lowest* significant peak of the row's histogram, not
    the highest (a raised sidewalk can outnumber the road's pixels in a row). A peak is a local
    maximum whose three-bin sum reaches ``road_min_votes · width``. The search window is
    ``±(road_window_rel · pred + road_window_px)`` around a prediction: the camera's flat road for
    the first rows, then a line through the last samples (slope within 0.5–1.5 × the camera's
    slant), so the track follows crests, sags and pitch errors past the calibrated horizon.

    Args:
        counts: (H, nbins) v-disparity counts, bins of ``cfg.road_bin_px``.
        flat: (H,) the camera's flat-road disparity per row (<= 0 above its horizon).
        width: image width (px).
        slant: the camera's road slant (px per row); from ``flat`` when omitted.

    Returns:
        (rows, disparities px, votes) of the rows that yielded a sample, rows increasing.
    """
    if slant is None:
        slant = float(np.median(np.diff(flat))) if len(flat) > 1 else 0.0
    return _track(np.ascontiguousarray(counts, dtype=np.float32), np.asarray(flat, dtype=np.float64),
                  float(slant), float(cfg.road_bin_px), float(cfg.road_window_rel), float(cfg.road_window_px),
                  float(cfg.road_min_votes * width), 24)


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


def _knot_rows(rows: np.ndarray, disp: np.ndarray, nk: int) -> np.ndarray:
    """``nk`` rows from the first to the last sample at geometrically spaced sample disparities.

    Equal steps in log disparity are equal steps in log distance: a crest 40 m ahead bends the
    profile within a few rows near the horizon, which evenly spaced rows would blur into one piece.
    """
    v_top, v_bot = int(rows[0]), int(rows[-1])
    mono = np.maximum.accumulate(disp)  # disparity grows down the image
    d0, d1 = max(mono[0], 0.25), mono[-1]
    if nk == 1 or d1 <= d0 * 1.01:
        return np.linspace(v_top, v_bot, nk)
    targets = np.geomspace(d0, d1, nk)
    knots = np.interp(targets, mono, rows.astype(float))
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
    knots = _knot_rows(rows, disp, nk)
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
    rows, disp, votes = road_samples(counts, flat, cfg, w, road_slant(camera))
    if len(rows) < cfg.min_road_rows:
        return np.where(flat > 0, flat, 0.0).astype(np.float32), False
    return fit_profile(rows, disp, votes, flat, cfg), True


def road_profile(disparity: np.ndarray, camera: CameraModel, cfg: StixelWorldConfig | None = None) -> np.ndarray:
    """(H,) float32 expected road disparity per row (px, 0 above the horizon); see :func:`estimate_road`."""
    return estimate_road(disparity, camera, cfg)[0]
