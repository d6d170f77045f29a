"""Geometric check of UON stixels: is the box the network drew an upright surface or road?

The appearance network's false positives are mostly flat: lane paint, a patch of another colour,
a stain. Seen by two cameras, a flat thing on the road moves with the road plane (its disparity
grows row by row with the road's slant), an upright one does not (one disparity over its rows).
For every UON stixel the box itself is therefore tested as FPHT tests a patch
(services/fpht/MODEL.md §2 and §5): the right image is sampled under both hypotheses,

* obstacle ``H_o``: d(v) = α, an upright surface facing the camera;
* road ``H_f``: d(v) = α + β·(v − v_bottom), the flat road's slant β;

α searched for each over ``search_px`` around the road's disparity at the stixel's foot row (an
obstacle stands on the road there), and the statistic is

    T = (SSD_f − SSD_o) / σ_r²,   σ_r² = 2σ² + (m·g)²

with the gain/offset-free SSD, σ the frame's noise and g² the box's mean squared horizontal
gradient. T > 0 where the upright plane explains the box better. Unlike an FPHT patch the box
follows the obstacle's own outline, so a 5 px tall object fills it instead of a corner of an 8 px
patch. Stixels with ``T <= verify_min_t`` are dropped, untextured boxes among them (T = 0: they
give no evidence, and on the held-out frames they were plain road); boxes whose samples would
leave the right image cannot be tested and are kept. A stixel's ``llr`` carries −T/2 (the
sign convention of FPHT's ``llr``: negative for obstacles), 0 where untested.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import horizon_row, road_disparity, road_slant
from services.common.stixels import select
from services.fpht.hypotheses import estimate_noise_sigma
from services.stereo.sgm import pair_scale, to_grey

PRESMOOTH_SIGMA_PX = 1.0  # as FPHT: widens the cost valleys so a coarse α grid finds the minimum
SEARCH_STEP_PX = 0.125  # α grid step of both hypotheses
COARSE = 4  # the search visits every 4th step first (0.5 px: the blurred cost valleys are wider)
BLUR_MARGIN_PX = 4  # beyond the 3 px reach of a σ = 1 Gaussian (OpenCV's 7-tap kernel)
NOISE_ROWS, NOISE_STRIPES = 32, 4  # where the frame's noise is estimated (_noise_sigma)


@numba.njit(cache=True)
def _sample(img, r, x):
    """Catmull-Rom cubic sample of row ``r`` at column ``x`` (x in [1, W − 3])."""
    i = int(np.floor(x))
    t = x - i
    t2 = t * t
    t3 = t2 * t
    return (img[r, i - 1] * (-t3 + 2 * t2 - t) + img[r, i] * (3 * t3 - 5 * t2 + 2)
            + img[r, i + 1] * (-3 * t3 + 4 * t2 + t) + img[r, i + 2] * (t3 - t2)) * 0.5


@numba.njit(cache=True)
def _ssd(left, right, mean, el, v0, v1, u0, u1, a, s):
    """Gain/offset-free SSD of one box against the right image sampled at d(v) = a + s·(v − v1)
    (inf where the right samples are flat)."""
    npx = (v1 - v0 + 1) * (u1 - u0)
    sw = 0.0
    sww = 0.0
    slw = 0.0
    for r in range(v0, v1 + 1):
        d = a + s * (r - v1)
        for c in range(u0, u1):
            y = _sample(right, r, c - d)
            sw += y
            sww += y * y
            slw += (left[r, c] - mean) * y
    ew = sww - sw * sw / npx
    if ew <= 0:
        return np.inf
    return 2.0 * el * (1.0 - slw / np.sqrt(el * ew))


@numba.njit(cache=True)
def _box_statistics(left, right, u0, u1, v0, v1, alpha0, d_lo, d_hi, slant, search_px, step_px, sigma,
                    model_error_px):
    """(n,) T of each box (rows v0 … v1 inclusive, columns u0 … u1 − 1): 0 where the box is untextured
    (its variance below the noise's: no evidence either way), NaN where a sample would leave the
    right image (the search's disparities span d_lo … d_hi, :func:`_search_span`)."""
    n = u0.shape[0]
    w = right.shape[1]
    out = np.full(n, np.nan)
    steps = int(np.floor(2 * search_px / step_px + 0.5)) + 1
    for i in range(n):
        rows = v1[i] - v0[i] + 1
        cols = u1[i] - u0[i]
        npx = rows * cols
        if npx < 2:
            continue
        mean = 0.0
        for r in range(v0[i], v1[i] + 1):
            for c in range(u0[i], u1[i]):
                mean += left[r, c]
        mean /= npx
        el = 0.0
        g2 = 0.0
        for r in range(v0[i], v1[i] + 1):
            for c in range(u0[i], u1[i]):
                x = left[r, c] - mean
                el += x * x
                if 0 < c < w - 1:
                    g = 0.5 * (left[r, c + 1] - left[r, c - 1])
                    g2 += g * g
        if el < npx * sigma * sigma:  # untextured: no evidence for either plane
            out[i] = 0.0
            continue
        g2 /= npx
        if u0[i] - d_hi[i] < 1 or u1[i] - 1 - d_lo[i] > w - 3:
            continue  # a sample would leave the right image
        best = np.full(2, np.inf)
        for hyp in range(2):
            s = slant if hyp == 1 else 0.0
            # coarse to fine: every COARSE-th step, then the steps around the coarse minimum
            k_best, c_best = -1, np.inf
            for k in range(0, steps, COARSE):
                c = _ssd(left, right, mean, el, v0[i], v1[i], u0[i], u1[i], alpha0[i] - search_px + k * step_px, s)
                if c < c_best:
                    k_best, c_best = k, c
            if k_best < 0:
                continue
            for k in range(max(0, k_best - COARSE + 1), min(steps, k_best + COARSE)):
                if k != k_best:
                    c_best = min(c_best, _ssd(left, right, mean, el, v0[i], v1[i], u0[i], u1[i],
                                              alpha0[i] - search_px + k * step_px, s))
            best[hyp] = c_best
        best_o, best_f = best[0], best[1]
        if np.isfinite(best_o) and np.isfinite(best_f):
            out[i] = (best_f - best_o) / (2 * sigma * sigma + model_error_px * model_error_px * g2)
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel before the first frame."""
    img = np.zeros((4, 8), np.float32)
    one = np.zeros(1, np.int64)
    _box_statistics(img, img, one + 3, one + 4, one, one + 1, np.ones(1), np.ones(1), np.ones(1), 0.1, 0.5, 0.25,
                    1.0, 0.1)


def box_statistics(left: np.ndarray, right: np.ndarray, cols: dict, camera: CameraModel, *,
                   search_px: float, model_error_px: float) -> np.ndarray:
    """(n,) T of each stixel box in ``cols`` (input pixels) on the pair ``left``, ``right`` (any
    8/16-bit RGB or grey, of ``camera``'s size); NaN where the box leaves the right image."""
    n = len(cols["u"])
    if n == 0:
        return np.zeros(0)
    if left.shape[:2] != (camera.height, camera.width) or right.shape[:2] != left.shape[:2]:
        raise ValueError(f"images {left.shape[:2]} / {right.shape[:2]} do not match the camera's "
                         f"{(camera.height, camera.width)}")
    h, w = left.shape[:2]
    u0 = np.clip(np.asarray(cols["u"], np.int64), 0, w)
    u1 = np.clip(u0 + np.asarray(cols["width"], np.int64), 0, w)
    v0 = np.clip(np.asarray(cols["v_top"], np.int64), 0, h - 1)
    v1 = np.clip(np.asarray(cols["v_bottom"], np.int64), 0, h - 1)
    alpha0 = np.asarray(road_disparity(v1 + 0.5, camera), np.float64)
    slant = float(road_slant(camera))
    scale = pair_scale(left, right)
    sigma = _noise_sigma(left, camera, scale)
    d_lo, d_hi = _search_span(alpha0, v1 - v0 + 1, slant, search_px)
    top, bottom = int(v0.min()), int(v1.max()) + 1
    gl, gr = _blurred_around(left, right, scale, u0, u1, v0, v1, d_lo, d_hi, top, bottom)
    return _box_statistics(gl, gr, u0, u1, v0 - top, v1 - top, alpha0, d_lo, d_hi, slant, float(search_px),
                           SEARCH_STEP_PX, sigma, float(model_error_px))


def _search_span(alpha0: np.ndarray, rows: np.ndarray, slant: float, search_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) disparity either hypothesis samples a box at: α within ±search_px of the
    foot's road disparity, the road hypothesis lowering it by the slant on every row above the foot."""
    return alpha0 - search_px - slant * rows, alpha0 + search_px


def _noise_sigma(left: np.ndarray, camera: CameraModel, scale: float | None) -> float:
    """σ of the raw left image below the horizon, as FPHT takes it (services/fpht/MODEL.md §5), from
    NOISE_STRIPES stripes of NOISE_ROWS rows spread over those rows, the central half of the width
    (about a tenth of the pixels: plenty for the estimator, a tenth of the cost)."""
    h, w = left.shape[:2]
    first = min(max(0, int(horizon_row(camera))), h - NOISE_ROWS)
    starts = np.linspace(max(0, first), max(0, h - NOISE_ROWS), NOISE_STRIPES).astype(int)
    stripes = [to_grey(left[r:r + NOISE_ROWS, w // 4: max(w // 4 + 3, 3 * w // 4)], "left", scale) for r in starts]
    block = np.concatenate(stripes, axis=0).astype(np.float32)
    return max(1.0, estimate_noise_sigma(block)) if min(block.shape) >= 3 else 1.0


def _blurred_around(left, right, scale, u0, u1, v0, v1, d_lo, d_hi, top: int, bottom: int):
    """Grey, blurred float32 rows ``top`` … ``bottom`` − 1 of both images, exact wherever the boxes'
    tests read them (the left box and its gradient's neighbours, the right columns the search can
    sample), elsewhere unset: each box's crops are converted and blurred with a margin of the blur's
    reach, so a frame costs its boxes' pixels, not the image's."""
    h, w = left.shape[:2]
    gl = np.zeros((bottom - top, w), np.float32)
    gr = np.zeros((bottom - top, w), np.float32)
    m = BLUR_MARGIN_PX
    for i in range(len(u0)):
        r0, r1 = max(0, int(v0[i]) - m), min(h, int(v1[i]) + 1 + m)
        for img, dst, c0, c1 in ((left, gl, int(u0[i]) - 1, int(u1[i]) + 1),
                                 (right, gr, int(np.floor(u0[i] - d_hi[i])) - 2, int(np.ceil(u1[i] - d_lo[i])) + 3)):
            c0, c1 = max(0, c0), min(w, c1)
            if c1 <= c0:
                continue
            a, b = max(0, c0 - m), min(w, c1 + m)
            crop = cv2.GaussianBlur(to_grey(img[r0:r1, a:b], "image", scale).astype(np.float32), (0, 0),
                                    PRESMOOTH_SIGMA_PX)
            dst[v0[i] - top:v1[i] + 1 - top, c0:c1] = crop[v0[i] - r0:v1[i] + 1 - r0, c0 - a:c1 - a]
    return gl, gr


def verified(cols: dict, left: np.ndarray, right: np.ndarray, camera: CameraModel, *, min_t: float | None,
             search_px: float, model_error_px: float) -> tuple[dict, int]:
    """The stixels that pass the check (T > ``min_t``, or not testable), with ``llr`` = −T/2, and how
    many were dropped. ``min_t`` None: nothing is tested."""
    if min_t is None or len(cols["u"]) == 0:
        return cols, 0
    t = box_statistics(left, right, cols, camera, search_px=search_px, model_error_px=model_error_px)
    cols = dict(cols)
    cols["llr"] = np.where(np.isnan(t), 0.0, -0.5 * t).astype(np.float32)  # the wire holds finite values only
    keep = ~(t <= min_t)  # NaN (untestable) is kept
    return select(cols, keep), int((~keep).sum())
