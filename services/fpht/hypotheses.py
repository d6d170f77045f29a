"""Direct planar hypothesis tests on image patches: numpy code vectorised over all patches at once,
and (``compiled``, the default for 8 px patches) the same sweeps per patch in numba
(:mod:`services.fpht.kernels`).

Model (services/fpht/MODEL.md has the derivation). For a patch with rows v and centre row v_c:

* free space ``H_f``: d(u, v) = α_f + Δd·(v − v_c), Δd = slant (the flat road's B/H);
* obstacle   ``H_o``: d(u, v) = α_o (fronto-parallel).

For each hypothesis α is searched on the intensities: the right image is resampled along the
hypothesis (gathers from a stack of sub-pixel shifted copies, all patches and offsets at once),
every candidate's residual is taken after removing gain and offset of the right patch
(normalised cross correlation), the best 1 px candidate is refined by a parabola, and candidate
patches get a second 1/4 px stage. The residual in left-image grey levels is
``SSD = 2·‖L_c‖²·(1 − ρ)``; its variance per pixel is σ_r² = 2σ² + (m·∂L/∂u)² (both images add
noise σ; m is the disparity error a planar model leaves). The test statistic is
``T = (SSD_f − SSD_o) / σ_r²``, twice the log generalised likelihood ratio of obstacle over free
space; ``llr = −T/2 = log L_f − log L_o`` (negative for obstacles, so the paper's eq. 4,
p = 1/(1 + exp(llr)), is high for obstacles).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from services.fpht import kernels

INTERPOLATIONS = ("linear", "cubic")


@dataclass(frozen=True)
class Grid:
    """Patch grid: top-left corners ``v_s`` (Gi,) and ``u_s`` (Gj,), all patches P×P."""

    v_s: np.ndarray
    u_s: np.ndarray
    size: int

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.v_s), len(self.u_s)

    @property
    def v_c(self) -> np.ndarray:
        return self.v_s + (self.size - 1) / 2.0

    @property
    def u_c(self) -> np.ndarray:
        return self.u_s + (self.size - 1) / 2.0


def make_grid(height: int, width: int, first_row: float, size: int, stride_v: int, stride_u: int,
              last_row: float | None = None) -> Grid:
    """Patches covering rows from ``first_row`` down to ``last_row`` (default the image bottom)."""
    top = int(np.clip(np.ceil(first_row), 0, max(height - size, 0)))
    bottom = height if last_row is None else int(np.clip(np.floor(last_row) + 1, top + size, height))
    v_s = np.arange(top, bottom - size + 1, stride_v, dtype=np.int32)
    u_s = np.arange(0, width - size + 1, stride_u, dtype=np.int32)
    return Grid(v_s=v_s, u_s=u_s, size=size)


def estimate_noise_sigma(image: np.ndarray) -> float:
    """Robust per-pixel noise σ (grey levels) of an image, from its Laplacian (Immerkær 1996).

    The mask [[1,−2,1],[−2,4,−2],[1,−2,1]] cancels locally planar intensity; its mean absolute
    response times sqrt(π/2)/6 estimates σ of white Gaussian noise.
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 3:
        raise ValueError(f"noise estimate needs a (H>=3, W>=3) image, got {img.shape}")
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    resp = cv2.filter2D(img, cv2.CV_32F, k)[1:-1, 1:-1]
    return float(np.sqrt(np.pi / 2.0) / 6.0 * np.mean(np.abs(resp)))


def _hgrad2(img: np.ndarray, top: int) -> np.ndarray:
    """Squared horizontal central difference of rows top … end (0 in the first/last column)."""
    g = np.zeros(img[top:].shape, np.float32)
    inner = g[:, 1:-1]
    np.subtract(img[top:, 2:], img[top:, :-2], out=inner)
    inner *= np.float32(0.5)
    return np.square(g, out=g)


def integral_sums(ii: np.ndarray, grid: Grid, top: int) -> np.ndarray:
    """(Gi, Gj) sums over every patch from an integral image whose row 0 is image row ``top``."""
    P = grid.size
    v0, u0 = (grid.v_s - top)[:, None], grid.u_s[None, :]
    return (ii[v0 + P, u0 + P] - ii[v0, u0 + P] - ii[v0 + P, u0] + ii[v0, u0]).astype(np.float32)


def left_patches(left: np.ndarray, grid: Grid) -> np.ndarray:
    """(Gi, P, Gj, P) float32 patches of the left image (mosaic layout, one gather)."""
    Gi, Gj = grid.shape
    P = grid.size
    vi = (grid.v_s[:, None] + np.arange(P)[None, :]).reshape(-1)
    ui = (grid.u_s[:, None] + np.arange(P)[None, :]).reshape(-1)
    # row gather then np.take along columns: several times faster than 2-D fancy indexing
    return np.take(np.asarray(left, np.float32)[vi], ui, axis=1).reshape(Gi, P, Gj, P)


def _kernel(frac: float, interpolation: str) -> np.ndarray:
    """Taps at x−1, x, x+1, x+2 that sample a row at x + frac (Catmull-Rom cubic or linear)."""
    f = frac
    if interpolation == "linear":
        return np.array([0.0, 1.0 - f, f, 0.0], np.float32)
    return np.array([(-f ** 3 + 2 * f ** 2 - f) / 2, (3 * f ** 3 - 5 * f ** 2 + 2) / 2,
                     (-3 * f ** 3 + 4 * f ** 2 + f) / 2, (f ** 3 - f ** 2) / 2], np.float32)


@dataclass(frozen=True)
class PhaseStack:
    """The right image pre-shifted by ``phases`` sub-pixel fractions: (Q, h, w) float32.

    Every strip row is a run of samples with one common fraction, so resampling reduces to a
    gather from the phase image of the nearest fraction (error ≤ 1/(2Q) px), far cheaper than a
    per-sample 2-D interpolation.
    """

    images: np.ndarray
    row0: int  # image row of images[:, 0]

    @property
    def phases(self) -> int:
        return self.images.shape[0]

    def runs(self, rows: np.ndarray, x_start: np.ndarray, length: int) -> np.ndarray:
        """Samples x_start + 0 … length − 1 of image ``rows`` (arrays broadcast together).

        x_start is rounded to the nearest 1/Q px; returns shape broadcast(rows, x_start) + (length,).
        """
        Q, h, w = self.images.shape
        q = np.floor(np.asarray(x_start, np.float32) * Q + 0.5)  # position in 1/Q px
        x0 = np.floor_divide(q, Q)
        phase = (q - x0 * Q).astype(np.int32)
        x0 = np.clip(x0, 0, w - length).astype(np.int32)
        r = (np.asarray(rows) - self.row0).astype(np.int32)
        base = phase * np.int32(h * w) + r * np.int32(w) + x0  # int32: Q·h·w < 2³¹
        # each start reads one contiguous run: index a (zero-copy) view of all runs
        every_run = np.lib.stride_tricks.sliding_window_view(self.images.reshape(-1), length)
        return every_run[base]


def phase_stack(right: np.ndarray, row0: int, phases: int = 8, interpolation: str = "cubic") -> PhaseStack:
    """Build the phase images of ``right`` for rows row0 … end."""
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
    src = np.ascontiguousarray(right[row0:], np.float32)
    out = np.empty((phases,) + src.shape, np.float32)
    out[0] = src  # both kernels sample x itself at phase 0 (taps 0, 1, 0, 0)
    for q in range(1, phases):
        k = _kernel(q / phases, interpolation)[None, :]
        cv2.filter2D(src, cv2.CV_32F, k, dst=out[q], anchor=(1, 0), borderType=cv2.BORDER_REPLICATE)
    return PhaseStack(out, row0)


def right_strips(stack: PhaseStack, grid: Grid, alpha0: np.ndarray, slant: float,
                 radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Right-image strips resampled along one hypothesis, for all patches and offsets.

    Strip sample m (0 ≤ m < P + 2K) of patch row p sits at x = u_s + m − K − α0 − slant·(p − c),
    so the window starting at m = k is the hypothesis with α = α0 + K − k.

    Returns (Gi, P, Gj, P + 2K) float32 strips and a (Gi, Gj) bool mask of patches whose strips
    stay inside the right image.
    """
    Gi, Gj = grid.shape
    P, K = grid.size, radius
    c = (P - 1) / 2.0
    p = np.arange(P, dtype=np.float32)
    x_start = (grid.u_s.astype(np.float32)[None, None, :] - K - alpha0.astype(np.float32)[:, None, :]
               - (slant * (p - c)).astype(np.float32)[None, :, None])  # (Gi, P, Gj)
    rows = grid.v_s[:, None] + np.arange(P)[None, :]  # (Gi, P)
    strips = stack.runs(rows[:, :, None], x_start, P + 2 * K)
    w = stack.images.shape[2]
    # sample positions span u_s - K - α0 - |slant|·c … u_s + P + K - 1 - α0 + |slant|·c
    spread = abs(slant) * c
    lo = grid.u_s[None, :] - K - alpha0 - spread
    hi = grid.u_s[None, :] + P + K - 1 - alpha0 + spread
    inside = (lo >= 1) & (hi <= w - 3)
    return strips, inside


def _window_sums(strip_cols: np.ndarray, P: int) -> np.ndarray:
    """Sliding sums of width P along the last axis: (..., P + 2K) → (..., 2K + 1).

    The first window is summed, each next one adds the sample entering and drops the one leaving.
    """
    nwin = strip_cols.shape[-1] - P + 1
    out = np.empty(strip_cols.shape[:-1] + (nwin,), strip_cols.dtype)
    out[..., 0] = strip_cols[..., :P].sum(axis=-1)
    for k in range(1, nwin):
        out[..., k] = out[..., k - 1] + strip_cols[..., k + P - 1] - strip_cols[..., k - 1]
    return out


def correlations(lc: np.ndarray, strips: np.ndarray, energy: np.ndarray | None = None) -> np.ndarray:
    """Normalised cross correlation ρ of every left patch with every window of its strip.

    Args:
        lc: (Gi, P, Gj, P) zero-mean left patches.
        strips: (Gi, P, Gj, P + 2K) right strips.
        energy: (Gi, Gj) ‖lc‖² when already known.
    Returns:
        (Gi, Gj, 2K + 1) float32 ρ ∈ [−1, 1] (0 where a window is flat).
    """
    P = lc.shape[1]
    nwin = strips.shape[3] - P + 1
    # centre each strip first (in place: strips is a fresh gather): float32 products of raw grey
    # values would cancel in 1 − ρ, which is where an offset of the right image would leak in
    np.subtract(strips, (np.einsum("apbm->ab", strips) / float(P * strips.shape[3]))[:, None, :, None], out=strips)
    cross = np.stack([np.einsum("apbq,apbq->ab", lc, strips[..., k:k + P]) for k in range(nwin)], axis=-1)
    col_sum = np.einsum("apbm->abm", strips)  # (Gi, Gj, P + 2K)
    col_sq = np.einsum("apbm,apbm->abm", strips, strips)
    # float64 here: ‖W_c‖² = Σw² − (Σw)²/n cancels most digits of raw grey values
    s1, s2 = _window_sums(np.stack([col_sum, col_sq]).astype(np.float64), P)
    n = float(P * P)
    var_w = np.maximum(s2 - s1 * s1 / n, 0.0)  # ‖W_c‖²
    if energy is None:
        energy = np.einsum("apbq,apbq->ab", lc, lc)
    norm_l = np.sqrt(energy)[..., None]
    denom = norm_l * np.sqrt(var_w)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(denom > 1e-6, cross / np.maximum(denom, 1e-12), 0.0)
    return np.clip(rho, -1.0, 1.0).astype(np.float32)


def refine_minimum(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-sample minimum of costs sampled at unit steps along the last axis.

    Returns (position as a float index, minimum value, whether the minimum is interior).
    A parabola through the best sample and its neighbours gives both (clipped to ±0.5).
    """
    n = cost.shape[-1]
    k = np.argmin(cost, axis=-1)
    kc = np.clip(k, 1, n - 2)
    c0 = np.take_along_axis(cost, kc[..., None], -1)[..., 0]
    cm = np.take_along_axis(cost, (kc - 1)[..., None], -1)[..., 0]
    cp = np.take_along_axis(cost, (kc + 1)[..., None], -1)[..., 0]
    curv = cm - 2 * c0 + cp
    interior = (k >= 1) & (k <= n - 2) & (curv > 1e-12)
    delta = np.where(interior, 0.5 * (cm - cp) / np.where(curv > 1e-12, curv, 1.0), 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    best = np.take_along_axis(cost, k[..., None], -1)[..., 0]
    vmin = np.where(interior, c0 - 0.25 * (cm - cp) * delta, best)
    pos = np.where(interior, kc + delta, k)
    return pos.astype(np.float32), np.minimum(vmin, best).astype(np.float32), interior


def fine_search(stack: PhaseStack, lc: np.ndarray, energy: np.ndarray, v_s: np.ndarray, u_s: np.ndarray,
                alpha: np.ndarray, slant, step: float = 0.25, half: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Second, sub-pixel stage of one hypothesis for a list of patches.

    The 1-px sweep leaves the minimum up to half a pixel off, and near a sharp valley its
    parabola misjudges the minimum *value* by far more than the noise; this stage samples
    α ± half·step at ``step`` px around the first estimate and fits the parabola there.

    Args:
        lc: (N, P, P) zero-mean left patches; energy: (N,) their ‖lc‖².
        v_s, u_s: (N,) top-left corners; alpha: (N,) first estimates, px.
        slant: the hypothesis' Δd, a number or (N,) per patch.
    Returns:
        (N,) refined α (px) and (N,) minimum SSD (grey levels²).
    """
    N, P, _ = lc.shape
    if N == 0:
        return alpha.astype(np.float32), np.zeros(0, np.float32)
    c = (P - 1) / 2.0
    p = np.arange(P, dtype=np.float32)
    rows = v_s[:, None] + np.arange(P)[None, :]  # (N, P)
    norm_l = np.sqrt(energy)
    n = float(P * P)
    costs = []
    slant = np.broadcast_to(np.asarray(slant, np.float32), alpha.shape)
    for j in range(-half, half + 1):
        x_start = u_s[:, None] - (alpha + j * step)[:, None] - slant[:, None] * (p - c)[None, :]
        win = stack.runs(rows, x_start, P)  # (N, P, P)
        win = win - (np.einsum("npq->n", win) / n)[:, None, None]  # centred (see correlations)
        cross = np.einsum("npq,npq->n", lc, win)
        s2 = np.einsum("npq,npq->n", win, win)
        denom = norm_l * np.sqrt(np.maximum(s2, 0.0))
        rho = np.where(denom > 1e-6, cross / np.maximum(denom, 1e-12), 0.0)
        costs.append(2.0 * energy * (1.0 - np.clip(rho, -1.0, 1.0)))
    pos, vmin, _ = refine_minimum(np.stack(costs, axis=-1))
    return (alpha + (pos - half) * step).astype(np.float32), vmin


@dataclass
class PatchStats:
    """Per-patch results, all (Gi, Gj)."""

    t: np.ndarray  # test statistic T = (SSD_f - SSD_o) / σ_r² (0 where not tested)
    ssd_f: np.ndarray  # grey levels²
    ssd_o: np.ndarray
    alpha_f: np.ndarray  # px, disparity of H_f at the patch centre row
    alpha_o: np.ndarray  # px, disparity of H_o
    energy: np.ndarray  # ‖L_c‖², grey levels²
    valid: np.ndarray  # bool: tested (strips inside the right image, textured)
    sigma: float  # noise σ of one image used, grey levels
    sigma_r2: np.ndarray | None = None  # per-patch residual variance, grey levels²

    @property
    def llr(self) -> np.ndarray:
        """log L_f − log L_o = −T/2 (negative for obstacles)."""
        return -0.5 * self.t


@dataclass(frozen=True)
class Prepared:
    """Per-frame inputs of the test: blurred left image, phase stack of the blurred right, σ."""

    left: np.ndarray
    stack: PhaseStack
    sigma: float
    grad2_integral: np.ndarray  # integral image of (∂L/∂u)² of the blurred left, rows stack.row0 … end


def prepare(left: np.ndarray, right: np.ndarray, top: int, *, presmooth_sigma: float = 0.0, phases: int = 8,
            interpolation: str = "cubic", sigma: float | None = None, sigma_min: float = 1.0) -> Prepared:
    """Noise σ (raw left image), optional blur and the right image's phase stack, rows top … end."""
    left = np.asarray(left, np.float32)
    right = np.asarray(right, np.float32)
    if sigma is None:
        sigma = estimate_noise_sigma(left[max(top, 0):])
    sigma = max(float(sigma), sigma_min)
    if presmooth_sigma > 0:
        left, right = (_blurred_rows(img, top, presmooth_sigma) for img in (left, right))
    ii = cv2.integral(_hgrad2(left, top), sdepth=cv2.CV_64F)
    return Prepared(left=left, stack=phase_stack(right, top, phases, interpolation), sigma=sigma, grad2_integral=ii)


def _blurred_rows(img: np.ndarray, top: int, sigma: float) -> np.ndarray:
    """A copy of ``img`` whose rows top … end are Gaussian-blurred (as one image; rows above kept)."""
    out = np.empty(img.shape, img.dtype)  # C-contiguous: OpenCV writes into out[top:] in place
    out[:top] = img[:top]
    cv2.GaussianBlur(img[top:], (0, 0), sigma, dst=out[top:], borderType=cv2.BORDER_REPLICATE)
    return out


def _coarse_sweep(stack, grid: Grid, lc, energy, alpha0, slant: float, radius: int, radius_free: int):
    """The 1 px sweep of both hypotheses with a parabola through the best cost: per hypothesis
    ("f" free space, "o" obstacle) the minimal SSD and its offset, and where every strip was inside."""
    ssd, alpha = {}, {}
    inside_all = np.ones(grid.shape, bool)
    for name, s, K in (("f", slant, radius_free), ("o", 0.0, radius)):
        strips, inside = right_strips(stack, grid, alpha0, s, K)
        rho = correlations(lc, strips, energy)
        cost = 2.0 * energy[..., None] * (1.0 - rho)  # SSD after gain/offset removal, grey levels²
        pos, vmin, _ = refine_minimum(cost)
        ssd[name] = vmin
        alpha[name] = alpha0 + K - pos
        inside_all &= inside
    return ssd, alpha, inside_all


def _refine_selected(stack, grid: Grid, lc, energy, ssd: dict, alpha: dict, sel, slant: float, free_slants,
                     fine_step: float, fine_half: int) -> None:
    """The sub-pixel second stage on the selected patches ``sel`` = (rows, cols), in place; H_f is
    the best of its admissible orientations."""
    ii, jj = sel
    lc_sel = lc[ii, :, jj, :]  # (N, P, P)
    e_sel, v_sel, u_sel = energy[ii, jj], grid.v_s[ii], grid.u_s[jj]
    a_o, v_o = fine_search(stack, lc_sel, e_sel, v_sel, u_sel, alpha["o"][ii, jj], 0.0, step=fine_step, half=fine_half)
    a_f0 = alpha["f"][ii, jj]
    slants = [np.full(len(ii), slant, np.float32)] if free_slants is None else free_slants(a_f0)
    best_a, best_v = None, None
    for sl in slants:
        a_f, v_f = fine_search(stack, lc_sel, e_sel, v_sel, u_sel, a_f0, sl, step=fine_step, half=fine_half)
        if best_v is None:
            best_a, best_v = a_f, v_f
        else:
            better = v_f < best_v
            best_a, best_v = np.where(better, a_f, best_a), np.where(better, v_f, best_v)
    alpha["o"][ii, jj], ssd["o"][ii, jj] = a_o, v_o
    alpha["f"][ii, jj], ssd["f"][ii, jj] = best_a, best_v


def _refine_selected_compiled(left, stack, grid: Grid, ssd: dict, alpha: dict, sel, slant: float, free_slants,
                              fine_step: float, fine_half: int) -> None:
    """:func:`_refine_selected` with the compiled kernel (services.fpht.kernels.fine_stage)."""
    ii, jj = sel
    a_f0 = alpha["f"][ii, jj]
    slants = [np.full(len(ii), slant, np.float32)] if free_slants is None else free_slants(a_f0)
    a_o, v_o, a_f, v_f = kernels.fine_stage(
        left, stack.images, stack.row0, grid.v_s[ii].astype(np.int64), grid.u_s[jj].astype(np.int64), grid.size,
        np.ascontiguousarray(alpha["o"][ii, jj], np.float32), np.ascontiguousarray(a_f0, np.float32),
        np.ascontiguousarray(np.stack(slants), np.float32), float(fine_step), int(fine_half))
    alpha["o"][ii, jj], ssd["o"][ii, jj] = a_o, v_o
    alpha["f"][ii, jj], ssd["f"][ii, jj] = a_f, v_f


def patch_statistics(left: np.ndarray, right: np.ndarray, grid: Grid, alpha0: np.ndarray, slant: float,
                     *, radius: int = 2, radius_free: int | None = None, sigma: float | None = None, sigma_min: float = 1.0,
                     min_texture_snr: float = 1.0, interpolation: str = "cubic",
                     phases: int = 8, model_sigma_px: float = 0.0, refine_above: float | None = None,
                     fine_step: float = 0.25, fine_half: int = 2, free_slants=None, presmooth_sigma: float = 0.0,
                     prepared: "Prepared | None" = None, compiled: bool = True,
                     skip: np.ndarray | None = None) -> PatchStats:
    """Both hypotheses and the GLRT statistic for every patch of ``grid``.

    Args:
        left, right: (h, w) float32 grey images (the same size, rectified).
        grid: patch grid from :func:`make_grid`.
        alpha0: (Gi, Gj) px, initial disparity of each patch (SGM or the road model).
        slant: Δd of the free-space hypothesis, px of disparity per image row.
        radius: offsets α0 − radius … α0 + radius are searched (1 px steps + parabola) for H_o.
        radius_free: the same for H_f (None: ``radius``).
        sigma: noise σ of one image in grey levels; None estimates it from ``left``.
        interpolation, phases: sub-pixel resampling of the right image (see :class:`PhaseStack`).
        model_sigma_px: σ of the disparity deviation a planar model leaves (px); adds
            model_sigma_px² · mean(∂L/∂u)² to the per-pixel residual variance of a patch.
        refine_above: patches whose first-stage T exceeds this get the sub-pixel second stage
            (:func:`fine_search`) for both hypotheses; None refines every tested patch.
        fine_step, fine_half: the second stage samples α ± fine_half·fine_step around the first.
        presmooth_sigma: Gaussian blur (px) of both images before matching. It widens the cost
            valleys so the 1 px sweep and its parabola find the minimum; σ is still estimated on
            the raw left image, which (residuals being correlated over the blur's area) keeps
            T = ΔSSD / (2σ²) on the scale of the unblurred white-noise likelihood ratio.
        free_slants: callable (N,) α_f → list of (N,) slants that H_f may take in the second stage
            (local road inclinations, see :func:`services.fpht.detector.inclined_slants`); the
            best fit counts. None: only ``slant``.
        prepared: the output of :func:`prepare` for these images, to share it between grids
            (then presmooth_sigma, phases, interpolation, sigma and sigma_min are its own).
        compiled: run the sweeps with the numba kernels (services.fpht.kernels), one patch at a
            time; False runs the vectorised numpy code. Both give the same values to float32 rounding.
        skip: (Gi, Gj) bool, patches left untested (valid False, T 0); the compiled code does not
            sweep them.
    """
    if left.shape != right.shape or left.ndim != 2:
        raise ValueError(f"left {left.shape} and right {right.shape} must be equal (h, w) images")
    if alpha0.shape != grid.shape:
        raise ValueError(f"alpha0 has shape {alpha0.shape}, the grid {grid.shape}")
    skip = np.zeros(grid.shape, bool) if skip is None else np.asarray(skip, bool)
    if skip.shape != grid.shape:
        raise ValueError(f"skip has shape {skip.shape}, the grid {grid.shape}")
    if prepared is None:
        prepared = prepare(left, right, int(grid.v_s.min(initial=0)), presmooth_sigma=presmooth_sigma,
                           phases=phases, interpolation=interpolation, sigma=sigma, sigma_min=sigma_min)
    elif int(grid.v_s.min(initial=prepared.stack.row0)) < prepared.stack.row0:
        raise ValueError("the grid starts above the rows the prepared images cover")
    left, stack, sigma = prepared.left, prepared.stack, prepared.sigma
    P = grid.size
    radius_free = radius if radius_free is None else radius_free
    sig2 = np.float32(sigma * sigma)
    compiled = compiled and P == kernels.PATCH
    if compiled:
        lc = None
        v_s, u_s = np.ascontiguousarray(grid.v_s, np.int64), np.ascontiguousarray(grid.u_s, np.int64)
        ssd_f, ssd_o, a_f, a_o, inside_all, energy = kernels.coarse_sweep(
            left, stack.images, stack.row0, v_s, u_s, P, np.ascontiguousarray(alpha0, np.float32), float(slant),
            radius, radius_free, np.float32(min_texture_snr * sig2), np.ascontiguousarray(skip))
        ssd, alpha = {"f": ssd_f, "o": ssd_o}, {"f": a_f, "o": a_o}
    else:
        lp = left_patches(left, grid)
        mean = np.einsum("apbq->ab", lp) / float(P * P)
        lc = lp - mean[:, None, :, None]
        energy = np.where(skip, np.float32(0.0), np.einsum("apbq,apbq->ab", lc, lc))  # as the kernel
        ssd, alpha, inside_all = _coarse_sweep(stack, grid, lc, energy, alpha0, slant, radius, radius_free)
    # residual variance per pixel: sensor noise of both images plus the intensity error a
    # disparity model error of model_sigma_px causes on this patch's horizontal gradients
    grad2 = integral_sums(prepared.grad2_integral, grid, stack.row0) / float(P * P)
    sigma_r2 = 2.0 * sig2 + model_sigma_px ** 2 * grad2
    textured = energy / (P * P) >= min_texture_snr * sig2
    valid = inside_all & textured & ~skip
    t = (ssd["f"] - ssd["o"]) / sigma_r2
    sel = valid if refine_above is None else valid & (t > refine_above)
    ii, jj = np.nonzero(sel)
    if len(ii) and compiled:
        _refine_selected_compiled(left, stack, grid, ssd, alpha, (ii, jj), slant, free_slants, fine_step, fine_half)
        t = (ssd["f"] - ssd["o"]) / sigma_r2
    elif len(ii):
        _refine_selected(stack, grid, lc, energy, ssd, alpha, (ii, jj), slant, free_slants, fine_step, fine_half)
        t = (ssd["f"] - ssd["o"]) / sigma_r2
    t = np.where(valid, t, 0.0).astype(np.float32)
    return PatchStats(t=t, ssd_f=ssd["f"], ssd_o=ssd["o"], alpha_f=alpha["f"].astype(np.float32),
                      alpha_o=alpha["o"].astype(np.float32), energy=energy.astype(np.float32),
                      valid=valid, sigma=sigma, sigma_r2=sigma_r2.astype(np.float32))
