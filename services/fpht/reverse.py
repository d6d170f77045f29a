"""The obstacle hypothesis tested the other way round: from the right image back to the left.

The forward test asks whether the left patch is better explained in the right image by the
road plane or by a fronto-parallel obstacle plane at α_o. Where neither fits well (a marking's
sharp edge that the sub-pixel sampling misses by a fraction of a pixel, a strip of road the right
camera sees only in part beside an object) the obstacle plane can win without anything standing
there. Mirroring the question gives independent evidence: take the right patch the obstacle
hypothesis pairs with the left one, R(p, q) = right(v + p, u + q − α_o), and ask which plane
explains R in the left image:

- obstacle: left(v + p, u + q), the left patch itself (the same pixel pairs as the forward H_o),
- free space: left(v + p, u + q − α_o + d(v + p) + δ), the road plane's disparity d of each row,
  offsets δ over ±``sweep_px`` (0.5 px steps and a parabola through the best).

On an obstacle R shows the object, and the road plane sends it to the left image beside or
above the object: a bad fit, and the reverse statistic T_r = ΔSSD / σ_r² is as large as the
forward one (a 5 cm box at 20 m: T_r up to 134). On paint or a shadow R shows road, which the road
plane finds in the left image: T_r ≤ 0 (tests/fpht/test_reverse.py). Both SSDs are
gain/offset-free, on images blurred, and with noise and residual variance estimated, as the
forward test's; like T, T_r is summed over the grey and the chroma channels the band tests. A
point is kept where T_r, too, exceeds the band's γ (FphtConfig.reverse_test).
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import road_disparity
from services.fpht import kernels
from services.fpht.hypotheses import Prepared, refine_minimum


class Channel(NamedTuple):
    """One channel's images as the forward test prepared them: the blurred left image (rows row0 …
    of it are read), the blurred right image's rows row0 …, and the channel's noise σ."""

    left: np.ndarray
    right: np.ndarray
    row0: int
    sigma: float

    @classmethod
    def of(cls, prepared: Prepared) -> "Channel":
        """From :func:`services.fpht.hypotheses.prepare`'s output: its phase stack's phase 0 is the
        blurred right image (copied, so that the other phases can be freed)."""
        return cls(prepared.left, prepared.stack.images[0].copy(), prepared.stack.row0, prepared.sigma)


def _windows(img: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """img sampled (cubic) at (rows, cols), float32 arrays broadcast to one shape (..., P, P)."""
    rows, cols = np.broadcast_arrays(rows, cols)
    shape = rows.shape
    # one map row per patch window (OpenCV's maps are limited to 32767 rows)
    width = shape[-1] * shape[-2]
    mx = np.ascontiguousarray(cols.reshape(-1, width), np.float32)
    my = np.ascontiguousarray(rows.reshape(-1, width), np.float32)
    return cv2.remap(img, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE).reshape(shape)


def _gain_free_ssd(rc: np.ndarray, er: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """SSD after gain/offset removal, 2‖R_c‖²(1 − ρ) as in the forward test: (N, K), of the
    zero-mean references ``rc`` (N, P, P) with energies ``er`` = ‖R_c‖² (N,) against candidates
    (N, K, P, P)."""
    cc = cand - cand.mean(axis=(2, 3), keepdims=True)
    ec = np.einsum("nkpq,nkpq->nk", cc, cc)
    cross = np.einsum("npq,nkpq->nk", rc, cc)
    rho = np.where(ec > 1e-6, cross / np.sqrt(np.maximum(er[:, None] * ec, 1e-12)), 0.0)
    return 2.0 * er[:, None] * (1.0 - np.clip(rho, -1.0, 1.0))


def _channel_statistic(left: np.ndarray, right: np.ndarray, rows: np.ndarray, cols: np.ndarray, alpha: np.ndarray,
                       d_row: np.ndarray, deltas: np.ndarray, sigma: float, model_sigma_px: float,
                       min_texture_snr: float) -> np.ndarray:
    """(n,) T_r of one channel pair (blurred), n patches: rows/cols (n, P), alpha (n,); 0 where
    the right patch is untextured (the channel adds nothing there, as forward)."""
    n, P = rows.shape
    a = alpha[:, None, None]
    ref = _windows(right, rows[:, :, None], cols[:, None, :] - a)  # R, (n, P, P)
    rc = ref - ref.mean(axis=(1, 2), keepdims=True)
    er = np.einsum("npq,npq->n", rc, rc)  # ‖R_c‖²
    textured = er / (P * P) >= min_texture_snr * sigma * sigma
    out = np.zeros(n)
    if not textured.any():
        return out
    # only where R is textured (in a chroma channel few points are): the rest adds nothing
    rc, er, rows, cols, a, d_row = rc[textured], er[textured], rows[textured], cols[textured], a[textured], d_row[textured]
    m = len(rc)
    own = left[rows.astype(np.intp)[:, :, None], cols.astype(np.intp)[:, None, :]]  # the left patches themselves
    fc = cols[:, None, None, :] - a[:, None] + d_row[:, None, :, None] + deltas[None, :, None, None]  # (m, K, P, P)
    free = _windows(left, rows[:, None, :, None], fc)
    ssd_o = _gain_free_ssd(rc, er, own[:, None])
    ssd_f = _gain_free_ssd(rc, er, free)
    # residual variance per pixel as forward: both images' noise plus what a model error of
    # model_sigma_px makes of the patch's horizontal gradients (central differences)
    grad2 = np.zeros(m)
    if model_sigma_px > 0:
        g = 0.5 * (own[:, :, 2:] - own[:, :, :-2])
        grad2 = np.einsum("npq,npq->n", g, g) / float(P * P)
    sigma_r2 = 2.0 * sigma * sigma + model_sigma_px ** 2 * grad2
    _, ssd_f_min, _ = refine_minimum(ssd_f)  # a parabola through the best offset and its neighbours
    out[textured] = (ssd_f_min - ssd_o[:, 0]) / sigma_r2
    return out


def reverse_statistic(channels: list[Channel], v_s: np.ndarray, u_s: np.ndarray, size: int, alpha_o: np.ndarray,
                      camera: CameraModel, *, model_sigma_px: float = 0.0, min_texture_snr: float = 1.0,
                      sweep_px: float = 1.0, step_px: float = 0.5, compiled: bool = True) -> np.ndarray:
    """(n,) reverse statistic T_r of n obstacle points (module docstring), summed over ``channels``.

    Args:
        channels: each channel's images as the forward test prepared them (:class:`Channel`),
            grey first, then any chroma channels (services.fpht.chroma). Only channels in which the right patch is textured
            (variance per pixel ≥ min_texture_snr·σ²) add their T_r, as forward.
        v_s, u_s: (n,) top-left corners of the points' patches (rows at or below the stacks' first
            row); size: the patch side P.
        alpha_o: (n,) the points' obstacle disparities, px.
        camera: the rig of these images (the road plane's disparity per row).
        model_sigma_px: as the forward test (FphtConfig).
        sweep_px, step_px: the free-space offsets δ searched (a parabola through the best and its
            neighbours gives the minimum).
        compiled: one point at a time in numba (services.fpht.kernels.reverse_points: OpenCV's
            cubic sampling, sums in float64), without the vectorised code's (points, offsets, P, P)
            temporaries, whose allocation alone cost thousands of page faults per frame; the same
            values to float32 rounding.
    """
    n = len(v_s)
    if n == 0:
        return np.zeros(0, np.float32)
    p = np.arange(size, dtype=np.float32)
    rows = np.asarray(v_s, np.float32)[:, None] + p[None, :]  # (n, P)
    cols = np.asarray(u_s, np.float32)[:, None] + p[None, :]
    alpha = np.asarray(alpha_o, np.float32)
    d_row = np.maximum(road_disparity(rows, camera), 0.0).astype(np.float32)  # (n, P)
    deltas = np.arange(-sweep_px, sweep_px + step_px / 2, step_px, dtype=np.float32)
    total = np.zeros(n)
    compiled = compiled and size == kernels.PATCH
    for ch in channels:
        if rows.min() < ch.row0:
            raise ValueError(f"patch rows from {int(rows.min())} lie above the prepared rows ({ch.row0} …)")
        if compiled:
            total += kernels.reverse_points(ch.left[ch.row0:], ch.right, np.asarray(v_s, np.int64) - ch.row0,
                                            np.asarray(u_s, np.int64), size, alpha, d_row, deltas, float(ch.sigma),
                                            float(model_sigma_px), float(min_texture_snr))
            continue
        total += _channel_statistic(ch.left[ch.row0:], ch.right, rows - ch.row0, cols, alpha, d_row, deltas,
                                    ch.sigma, model_sigma_px, min_texture_snr)
    return total.astype(np.float32)
