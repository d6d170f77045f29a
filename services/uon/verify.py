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
sign convention of FPHT's ``llr``: negative for obstacles), NaN where untested.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from proto.messages import CameraModel
from services.common.geometry import road_disparity, road_slant
from services.common.stixels import select
from services.fpht.hypotheses import estimate_noise_sigma
from services.stereo.sgm import pair_to_grey

PRESMOOTH_SIGMA_PX = 1.0  # as FPHT: widens the cost valleys so a coarse α grid finds the minimum
SEARCH_STEP_PX = 0.125  # α grid step of both hypotheses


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
def _box_statistics(left, right, u0, u1, v0, v1, alpha0, slant, search_px, step_px, sigma, model_error_px):
    """(n,) T of each box (rows v0 … v1 inclusive, columns u0 … u1 − 1): 0 where the box is untextured
    (its variance below the noise's: no evidence either way), NaN where a sample would leave the
    right image."""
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
        d_max = alpha0[i] + search_px  # the road hypothesis lowers d above the foot row
        d_min = alpha0[i] - search_px - slant * rows
        if u0[i] - d_max < 1 or u1[i] - 1 - d_min > w - 3:
            continue  # a sample would leave the right image
        best_o = np.inf
        best_f = np.inf
        for k in range(steps):
            a = alpha0[i] - search_px + k * step_px
            for hyp in range(2):
                s = slant if hyp == 1 else 0.0
                sw = 0.0
                sww = 0.0
                slw = 0.0
                for r in range(v0[i], v1[i] + 1):
                    d = a + s * (r - v1[i])
                    for c in range(u0[i], u1[i]):
                        y = _sample(right, r, c - d)
                        sw += y
                        sww += y * y
                        slw += (left[r, c] - mean) * y
                ew = sww - sw * sw / npx
                if ew <= 0:
                    continue
                ssd = 2.0 * el * (1.0 - slw / np.sqrt(el * ew))
                if hyp == 0:
                    best_o = min(best_o, ssd)
                else:
                    best_f = min(best_f, ssd)
        if np.isfinite(best_o) and np.isfinite(best_f):
            out[i] = (best_f - best_o) / (2 * sigma * sigma + model_error_px * model_error_px * g2)
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel before the first frame."""
    img = np.zeros((4, 8), np.float32)
    one = np.zeros(1, np.int64)
    _box_statistics(img, img, one + 3, one + 4, one, one + 1, np.ones(1), 0.1, 0.5, 0.25, 1.0, 0.1)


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
    # only the rows the boxes use (and the blur's reach) are converted
    top, bottom = max(0, int(v0.min()) - 4), min(h, int(v1.max()) + 5)
    gl, gr = (g.astype(np.float32) for g in pair_to_grey(left[top:bottom], right[top:bottom]))
    # the noise of the raw image, on the same rows (road and obstacles, below the horizon)
    sigma = max(1.0, estimate_noise_sigma(gl)) if gl.shape[0] >= 3 else 1.0
    if PRESMOOTH_SIGMA_PX > 0:
        gl = cv2.GaussianBlur(gl, (0, 0), PRESMOOTH_SIGMA_PX)
        gr = cv2.GaussianBlur(gr, (0, 0), PRESMOOTH_SIGMA_PX)
    alpha0 = np.asarray(road_disparity(v1 + 0.5, camera), np.float64)
    return _box_statistics(gl, gr, u0, u1, v0 - top, v1 - top, alpha0, float(road_slant(camera)),
                           float(search_px), SEARCH_STEP_PX, sigma, float(model_error_px))


def verified(cols: dict, left: np.ndarray, right: np.ndarray, camera: CameraModel, *, min_t: float | None,
             search_px: float, model_error_px: float) -> tuple[dict, int]:
    """The stixels that pass the check (T > ``min_t``, or not testable), with ``llr`` = −T/2, and how
    many were dropped. ``min_t`` None: nothing is tested."""
    if min_t is None or len(cols["u"]) == 0:
        return cols, 0
    t = box_statistics(left, right, cols, camera, search_px=search_px, model_error_px=model_error_px)
    cols = dict(cols)
    cols["llr"] = (-0.5 * t).astype(np.float32)
    keep = ~(t <= min_t)  # NaN (untestable) is kept
    return select(cols, keep), int((~keep).sum())
