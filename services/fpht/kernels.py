"""The hot loops of FPHT compiled with numba, one patch at a time (serial: the process's cores are
shared with SGM and the other stages; services/common/runtime.py pins one thread per pool).

Same model, same sampling and the same float32 steps as the vectorised numpy code: the right
image is read from the phase stack (one run of samples per patch row, at the nearest 1/Q px),
each window's residual is the gain/offset-free SSD 2‖L_c‖²(1 − ρ), and a parabola through the
best 1 px step and its neighbours gives the minimum. The numpy code centres the right strips in
float32 and sums with numpy's float32 reductions; here sums run in float64 on the raw samples
(Σ L_c·W needs no centring, L_c having zero mean; ‖W_c‖² = Σw² − (Σw)²/n), and ρ, the costs and
α are rounded to float32 where numpy's are, so values agree to float32 rounding
(tests/fpht/test_kernels.py compares both).

A patch's work stays in cache (a few hundred samples) instead of the (Gi, P, Gj, P + 2K)
mosaics of the numpy path, and nothing is gathered twice. Also here: the visibility share
(visibility.hidden_share on the grid's rows only), the tall-surface mask, the per-patch SGM sums,
the stixels' fit to SGM and their tall-surface test, and the clusters' union-find, each giving
the numpy code's values exactly; and the reverse test's statistic (services.fpht.reverse), which
samples as its numpy code's cv2.remap does and agrees with it to float32 rounding.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from services.common.bands import TALL_TEST_SPAN

PATCH = 8  # the patch side the kernels are compiled for (a constant: the loops unroll)


@numba.njit(cache=True, inline="always")
def _phase_index(x_start, Q, w, length):
    """(phase, first column) of a run starting at x_start (float32), as PhaseStack.runs."""
    qi = int(np.floor(np.float32(np.float32(x_start * np.float32(Q)) + np.float32(0.5))))
    x = qi // Q
    phase = qi - x * Q
    if x < 0:
        x = 0
    if x > w - length:
        x = w - length
    return phase, x


# the sums below may be reassociated (float64 accumulators of float32 values: the order changes
# nothing at float32 precision) so that LLVM vectorises them
_SUMS = {"reassoc", "nsz"}


@numba.njit(cache=True, fastmath=_SUMS, inline="always")
def _cross(lc, strip, k, P):
    """Σ lc[p, q] · strip[p, k + q] in float64."""
    cr = 0.0
    for p in range(PATCH):
        for q in range(PATCH):
            cr += np.float64(lc[p, q]) * np.float64(strip[p, k + q])
    return cr


@numba.njit(cache=True, fastmath=_SUMS, inline="always")
def _cross3(lc, strip, P):
    """The three crosses of a 1 px sweep with K = 1 (windows at strip columns 0, 1, 2) in one pass."""
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    for p in range(PATCH):
        for q in range(PATCH):
            l = np.float64(lc[p, q])
            c0 += l * np.float64(strip[p, q])
            c1 += l * np.float64(strip[p, q + 1])
            c2 += l * np.float64(strip[p, q + 2])
    return c0, c1, c2


@numba.njit(cache=True, fastmath=_SUMS, inline="always")
def _total(a):
    """Σ of a 2-D float32 array in float64."""
    s = 0.0
    for p in range(a.shape[0]):
        for q in range(a.shape[1]):
            s += a[p, q]
    return s


@numba.njit(cache=True, fastmath=_SUMS, inline="always")
def _moments(win, lc):
    """(Σ lc·win, Σ win, Σ win²) in float64."""
    cr = 0.0
    s1 = 0.0
    s2 = 0.0
    for p in range(win.shape[0]):
        for q in range(win.shape[1]):
            s = np.float64(win[p, q])
            cr += np.float64(lc[p, q]) * s
            s1 += s
            s2 += s * s
    return cr, s1, s2


@numba.njit(cache=True, fastmath=_SUMS, inline="always")
def _energy(lc):
    e = 0.0
    for p in range(lc.shape[0]):
        for q in range(lc.shape[1]):
            e += np.float64(lc[p, q]) * np.float64(lc[p, q])
    return e


@numba.njit(cache=True, inline="always")
def _left_patch(left, v, u, P, lc):
    """Zero-mean left patch into lc (P, P) float32; returns ‖lc‖² (float32)."""
    P = PATCH
    patch = left[v:v + P, u:u + P]
    mean = np.float32(np.float32(_total(patch)) / np.float32(P * P))
    for p in range(P):
        for q in range(P):
            lc[p, q] = np.float32(patch[p, q] - mean)
    return np.float32(_energy(lc))


@numba.njit(cache=True, inline="always")
def _parabola(cost, n):
    """refine_minimum for one patch: (position as float index, minimum value), float32."""
    k = 0
    for i in range(1, n):
        if cost[i] < cost[k]:
            k = i
    kc = min(max(k, 1), n - 2)
    c0, cm, cp = cost[kc], cost[kc - 1], cost[kc + 1]
    curv = np.float32(np.float32(cm - np.float32(2.0) * c0) + cp)
    best = cost[k]
    interior = k >= 1 and k <= n - 2 and curv > 1e-12
    if not interior:
        return np.float32(k), best
    delta = np.float32(np.float32(np.float32(0.5) * np.float32(cm - cp)) / curv)
    delta = min(max(delta, np.float32(-0.5)), np.float32(0.5))
    vmin = np.float32(c0 - np.float32(np.float32(np.float32(0.25) * np.float32(cm - cp)) * delta))
    return np.float32(np.float64(kc) + np.float64(delta)), min(vmin, best)


@numba.njit(cache=True)
def _sweep_one(images, row0, v, u, lc, energy, norm_l, alpha0, slant, K, strip, colsum, colsq, cost):
    """The 1 px sweep of one hypothesis for one patch: (α, minimal SSD, strips inside the image)."""
    Q, h, w = images.shape
    P = PATCH
    L = P + 2 * K
    c = np.float32((P - 1) / 2.0)
    for p in range(P):
        # numpy: a float64 slant times the float32 row offset, rounded to float32
        sl = np.float32(np.float64(slant) * np.float64(np.float32(np.float32(p) - c)))
        x_start = np.float32(np.float32(np.float32(np.float32(u) - np.float32(K)) - alpha0) - sl)
        phase, x = _phase_index(x_start, Q, w, L)
        r = v + p - row0
        for m in range(L):
            strip[p, m] = images[phase, r, x + m]
    # Σ lc·W = Σ lc·(W − mean W) (lc has zero mean), and ‖W_c‖² = Σw² − (Σw)²/n in float64 keeps
    # the digits the numpy code keeps by centring the strips in float32 first
    for m in range(L):
        colsum[m] = 0.0
        colsq[m] = 0.0
    for p in range(P):
        for m in range(L):
            s = np.float64(strip[p, m])
            colsum[m] += s
            colsq[m] += s * s
    if K == 1:
        x0, x1, x2 = _cross3(lc, strip, P)
    n = float(P * P)
    s1 = 0.0
    s2 = 0.0
    for m in range(P):
        s1 += colsum[m]
        s2 += colsq[m]
    for k in range(2 * K + 1):
        if k > 0:
            s1 = s1 + colsum[k + P - 1] - colsum[k - 1]
            s2 = s2 + colsq[k + P - 1] - colsq[k - 1]
        if K == 1:
            cross = np.float32(x0 if k == 0 else (x1 if k == 1 else x2))
        else:
            cross = np.float32(_cross(lc, strip, k, P))
        var_w = max(s2 - s1 * s1 / n, 0.0)
        denom = np.float64(norm_l) * math.sqrt(var_w)
        rho = cross / max(denom, 1e-12) if denom > 1e-6 else 0.0
        rho32 = np.float32(min(max(rho, -1.0), 1.0))
        cost[k] = np.float32(np.float32(np.float32(2.0) * energy) * np.float32(np.float32(1.0) - rho32))
    pos, vmin = _parabola(cost, 2 * K + 1)
    return np.float32(np.float32(alpha0 + np.float32(K)) - pos), vmin


@numba.njit(cache=True, inline="always")
def _inside(u, alpha0, slant, K, P, w):
    """Whether every strip sample of the hypothesis lies inside the right image (right_strips)."""
    spread = abs(np.float64(slant)) * np.float64((P - 1) / 2.0)
    lo = np.float64(u - K) - np.float64(alpha0) - spread
    hi = np.float64(u + P + K - 1) - np.float64(alpha0) + spread
    return lo >= 1 and hi <= w - 3


@numba.njit(cache=True)
def coarse_sweep(left, images, row0, v_s, u_s, P, alpha0, slant, K_o, K_f, texture_min, skip):
    """Both hypotheses' 1 px sweeps on every patch of a grid, one patch after the other.

    Patches that cannot be tested (left variance per pixel below ``texture_min``, or a strip
    leaving the right image) and those ``skip`` (Gi, Gj) bool names are not swept: their SSDs
    are 0 and their α the initial one; a skipped patch's energy is not computed either (0).
    Returns (Gi, Gj) arrays: ssd_f, ssd_o, alpha_f, alpha_o (float32), inside (bool), energy
    (float32, ‖L_c‖²).
    """
    Gi, Gj = v_s.shape[0], u_s.shape[0]
    w = images.shape[2]
    ssd_f = np.zeros((Gi, Gj), np.float32)
    ssd_o = np.zeros((Gi, Gj), np.float32)
    alpha_f = np.empty((Gi, Gj), np.float32)
    alpha_o = np.empty((Gi, Gj), np.float32)
    energy = np.empty((Gi, Gj), np.float32)
    inside = np.empty((Gi, Gj), np.bool_)
    K = max(K_o, K_f)
    for i in range(Gi):
        lc = np.empty((PATCH, PATCH), np.float32)
        strip = np.empty((PATCH, PATCH + 2 * K), np.float32)
        colsum = np.empty(PATCH + 2 * K, np.float64)
        colsq = np.empty(PATCH + 2 * K, np.float64)
        cost = np.empty(2 * K + 1, np.float32)
        v = v_s[i]
        for j in range(Gj):
            u = u_s[j]
            a0 = alpha0[i, j]
            ins = _inside(u, a0, slant, K_f, P, w) and _inside(u, a0, 0.0, K_o, P, w)
            inside[i, j] = ins
            alpha_f[i, j], alpha_o[i, j] = a0, a0
            if skip[i, j]:
                energy[i, j] = 0.0
                continue
            e = _left_patch(left, v, u, P, lc)
            energy[i, j] = e
            if not ins or np.float32(e / np.float32(P * P)) < texture_min:
                continue
            norm_l = np.float32(math.sqrt(e))
            alpha_f[i, j], ssd_f[i, j] = _sweep_one(images, row0, v, u, lc, e, norm_l, a0, np.float64(slant), K_f,
                                                    strip, colsum, colsq, cost)
            alpha_o[i, j], ssd_o[i, j] = _sweep_one(images, row0, v, u, lc, e, norm_l, a0, 0.0, K_o, strip,
                                                    colsum, colsq, cost)
    return ssd_f, ssd_o, alpha_f, alpha_o, inside, energy


@numba.njit(cache=True)
def _fine_one(images, row0, v, u, lc, energy, norm_l, alpha, slant, step, half, win, cost):
    """fine_search for one patch and one slant: (refined α, minimum SSD), float32."""
    Q, h, w = images.shape
    P = PATCH
    c = np.float32((P - 1) / 2.0)
    for jj in range(2 * half + 1):
        j = jj - half
        a = np.float32(alpha + np.float32(j * step))
        for p in range(P):
            sl = np.float32(slant * np.float32(np.float32(p) - c))
            x_start = np.float32(np.float64(u) - np.float64(a) - np.float64(sl))
            phase, x = _phase_index(x_start, Q, w, P)
            r = v + p - row0
            for q in range(P):
                win[p, q] = images[phase, r, x + q]
        cr, s1, s2 = _moments(win, lc)
        s2 = max(s2 - s1 * s1 / float(P * P), 0.0)  # ‖W_c‖², float64 (see _sweep_one)
        denom = np.float32(norm_l * np.float32(math.sqrt(s2)))
        rho = np.float32(np.float32(cr) / max(denom, np.float32(1e-12))) if denom > 1e-6 else np.float32(0.0)
        rho = min(max(rho, np.float32(-1.0)), np.float32(1.0))
        cost[jj] = np.float32(np.float32(np.float32(2.0) * energy) * np.float32(np.float32(1.0) - rho))
    pos, vmin = _parabola(cost, 2 * half + 1)
    return np.float32(alpha + np.float32(np.float32(pos - np.float32(half)) * np.float32(step))), vmin


@numba.njit(cache=True)
def fine_stage(left, images, row0, v_s, u_s, P, alpha_o, alpha_f, slants, step, half):
    """The second stage of both hypotheses for N listed patches (top-left corners v_s, u_s).

    slants: (S, N) float32 free-space slants per patch; H_f keeps the first of the best fits.
    Returns (N,) arrays α_o, SSD_o, α_f, SSD_f (float32).
    """
    N = v_s.shape[0]
    S = slants.shape[0]
    out_ao = np.empty(N, np.float32)
    out_so = np.empty(N, np.float32)
    out_af = np.empty(N, np.float32)
    out_sf = np.empty(N, np.float32)
    for n in range(N):
        lc = np.empty((PATCH, PATCH), np.float32)
        win = np.empty((PATCH, PATCH), np.float32)
        cost = np.empty(2 * half + 1, np.float32)
        v, u = v_s[n], u_s[n]
        e = _left_patch(left, v, u, P, lc)
        norm_l = np.float32(math.sqrt(e))
        out_ao[n], out_so[n] = _fine_one(images, row0, v, u, lc, e, norm_l, alpha_o[n], np.float32(0.0), step,
                                         half, win, cost)
        best_a, best_v = _fine_one(images, row0, v, u, lc, e, norm_l, alpha_f[n], slants[0, n], step, half, win,
                                   cost)
        for s in range(1, S):
            a, val = _fine_one(images, row0, v, u, lc, e, norm_l, alpha_f[n], slants[s, n], step, half, win, cost)
            if val < best_v:
                best_a, best_v = a, val
        out_af[n], out_sf[n] = best_a, best_v
    return out_ao, out_so, out_af, out_sf


@numba.njit(cache=True, inline="always")
def _grid_rows(v_s, P):
    """(first, one past the last) image row the grid's patches cover."""
    r0, r1 = v_s[0], v_s[0] + P
    for i in range(v_s.shape[0]):
        r0 = min(r0, v_s[i])
        r1 = max(r1, v_s[i] + P)
    return r0, r1


@numba.njit(cache=True)
def tall_surface_mask(disparity, up_per_px, tol_px, tol_rel, near_px=np.inf):
    """visibility.tall_surface_mask, the same float32 steps: (h, w) bool. up_per_px = max_height_m ·
    fy / (fx·B): rows of max_height_m per px of disparity."""
    h, w = disparity.shape
    out = np.zeros((h, w), np.bool_)
    k, tol_a, tol_r = np.float32(up_per_px), np.float32(tol_px), np.float32(tol_rel)
    for r in range(h):
        for u in range(w):
            d = disparity[r, u]
            if not d > 0:
                continue
            if d >= near_px:
                out[r, u] = True
                continue
            up = int(np.rint(np.float32(k * d)))
            ra = min(max(r - up, 0), h - 1)
            out[r, u] = up > 0 and abs(np.float32(disparity[ra, u] - d)) <= np.float32(tol_a + np.float32(tol_r * d))
    return out


@numba.njit(cache=True, inline="always")
def _hidden_pixels(o, tol, rd, u0, P):
    """Of a patch row's P pixels from column u0, how many are hidden (as road of disparity rd) by a
    nearest right-hand occluder reaching o = min(u' - d(u')) (inf: none); visibility's formula."""
    fh = math.floor(np.float64(np.float32(np.float32(o + tol) + rd)) - np.float64(u0)) + 1.0
    if not math.isfinite(fh):
        fh = float(P)
    return P - min(max(fh, 0.0), float(P))


@numba.njit(cache=True)
def hidden_share(disparity, road_d, v_s, u_s, P, tol_px, occluder):
    """visibility.hidden_share on the grid's rows only, the same float32 steps: (Gi, Gj) float64.
    ``occluder``: (h, w) bool, the pixels that may occlude (e.g. :func:`tall_surface_mask`; all
    True for every valid pixel)."""
    w = disparity.shape[1]
    Gi, Gj = v_s.shape[0], u_s.shape[0]
    out = np.zeros((Gi, Gj), np.float64)
    if Gi == 0 or Gj == 0:
        return out
    r0, r1 = _grid_rows(v_s, P)
    occ = np.empty((r1 - r0, Gj), np.float32)
    suffix = np.empty(w + 1, np.float32)
    for r in range(r0, r1):
        suffix[w] = np.inf
        for u in range(w - 1, -1, -1):
            d = disparity[r, u]
            x = np.float32(np.float32(u) - d) if d > 0 and occluder[r, u] else np.float32(np.inf)
            suffix[u] = min(suffix[u + 1], x)
        for j in range(Gj):
            occ[r - r0, j] = suffix[min(u_s[j] + P, w)]
    tol = np.float32(tol_px)
    for i in range(Gi):
        for j in range(Gj):
            s = 0.0
            for p in range(P):
                r = v_s[i] + p
                s += _hidden_pixels(occ[r - r0, j], tol, road_d[r], u_s[j], P)
            out[i, j] = s / float(P * P)
    return out


@numba.njit(cache=True)
def disparity_sums(disparity, v_s, u_s, P):
    """Per patch: the sum of its valid (> 0) disparities and their number, (Gi, Gj) float32 each,
    from integral images over the grid's rows like detector.initial_disparity's (float64 running
    row sums added to the row above, as cv2.integral; counts exact)."""
    h, w = disparity.shape
    Gi, Gj = v_s.shape[0], u_s.shape[0]
    total = np.zeros((Gi, Gj), np.float32)
    count = np.zeros((Gi, Gj), np.float32)
    if Gi == 0 or Gj == 0:
        return total, count
    r0, r1 = _grid_rows(v_s, P)
    ii = np.zeros((r1 - r0 + 1, w + 1), np.float64)
    nn = np.zeros((r1 - r0 + 1, w + 1), np.int32)
    for r in range(r0, r1):
        s = 0.0
        c = 0
        y = r - r0 + 1
        for u in range(w):
            d = disparity[r, u]
            if d > 0:
                s += np.float64(d)
                c += 1
            ii[y, u + 1] = ii[y - 1, u + 1] + s
            nn[y, u + 1] = nn[y - 1, u + 1] + c
    for i in range(Gi):
        a, b = v_s[i] - r0, v_s[i] - r0 + P
        for j in range(Gj):
            x0, x1 = u_s[j], u_s[j] + P
            total[i, j] = np.float32(ii[b, x1] - ii[a, x1] - ii[b, x0] + ii[a, x0])
            count[i, j] = np.float32(nn[b, x1] - nn[a, x1] - nn[b, x0] + nn[a, x0])
    return total, count


@numba.njit(cache=True, inline="always")
def _span(counts, need):
    """(first, last) index whose count is at least ``need``; (-1, -1) when none is."""
    first, last = -1, -1
    for i in range(counts.shape[0]):
        if counts[i] >= need:
            if first < 0:
                first = i
            last = i
    return first, last


@numba.njit(cache=True)
def fit_boxes(u, width, v_top, v_bot, disp, disparity, tol_px, tol_rel, min_share, drop_share):
    """detector.fit_to_disparity per stixel (drop_share < 0: None): new (u, width, v_top, v_bot)
    int64 arrays and the keep mask, the same float32 comparisons and integer shares."""
    n = u.shape[0]
    u2, w2, t2, b2 = u.astype(np.int64), width.astype(np.int64), v_top.astype(np.int64), v_bot.astype(np.int64)
    keep = np.ones(n, np.bool_)
    ta, tr = np.float32(tol_px), np.float32(tol_rel)
    for i in range(n):
        d = np.float32(disp[i])
        tol = np.float32(ta + np.float32(tr * d))
        r0, c0 = t2[i], u2[i]
        rows, cols = b2[i] - r0 + 1, w2[i]
        agree = np.zeros((max(rows, 0), max(cols, 0)), np.bool_)
        total, valid = 0, 0
        for r in range(rows):
            for c in range(cols):
                x = disparity[r0 + r, c0 + c]
                if x > 0:
                    valid += 1
                if abs(np.float32(x - d)) <= tol:
                    agree[r, c] = True
                    total += 1
        size = rows * cols
        if total < max(min_share * size, 1.0):
            if drop_share >= 0 and size > 0 and valid / size >= drop_share:
                keep[i] = False
            continue
        row_k = np.zeros(rows, np.int64)
        for r in range(rows):
            for c in range(cols):
                row_k[r] += agree[r, c]
        first, last = _span(row_k, (cols + 1) // 2)  # rows where at least half the pixels agree
        if first < 0:
            first, last = _span(row_k, 1)
        n_rows = last - first + 1
        col_k = np.zeros(cols, np.int64)  # over those rows, then (if no column has half) over all
        col_all = np.zeros(cols, np.int64)
        for r in range(rows):
            for c in range(cols):
                col_all[c] += agree[r, c]
                if first <= r <= last:
                    col_k[c] += agree[r, c]
        c_first, c_last = _span(col_k, (n_rows + 1) // 2)
        if c_first < 0:
            c_first, c_last = _span(col_all, 1)
        t2[i], b2[i] = r0 + first, r0 + last
        u2[i], w2[i] = c0 + c_first, c_last - c_first + 1
    return u2, w2, t2, b2, keep


@numba.njit(cache=True)
def tall_boxes(u, width, v_bot, disp, disparity, rows_per_px, tol_px, tol_rel, reach_px, lo, hi, nearer=False,
               min_valid=-1.0):
    """detector.on_tall_surface per stixel: (n,) bool. rows_per_px = fy · max_height_m / (fx·B); the rows
    read are lo … hi × max_height_m above the foot; min_valid < 0: no valid-share rule (min_valid_share None)."""
    n = u.shape[0]
    w_img = disparity.shape[1]
    out = np.zeros(n, np.bool_)
    ta, tr = np.float32(tol_px), np.float32(tol_rel)
    for i in range(n):
        d = np.float32(disp[i])
        rows = rows_per_px * np.float64(d)
        v0 = int(math.floor(v_bot[i] - hi * rows))
        v1 = int(math.ceil(v_bot[i] - lo * rows))
        if v0 < 0 or v1 <= v0:
            continue
        a = max(int(u[i]) - reach_px, 0)
        b = min(int(u[i] + width[i]) + reach_px, w_img)
        m = min(int(width[i]), b - a)
        if m < 1:
            continue
        tol = np.float32(ta + np.float32(tr * d))
        agreeing = np.zeros(b - a, np.int64)
        valid = np.zeros(b - a, np.int64)
        for c in range(a, b):
            k = 0
            q = 0
            for r in range(v0, v1):
                x = disparity[r, c]
                e = np.float32(x - d)
                if abs(e) <= tol or (nearer and e > tol):
                    k += 1
                if x > 0:
                    q += 1
            agreeing[c - a] = k
            valid[c - a] = q
        total = m * (v1 - v0)
        s = 0
        t = 0
        hit = False
        for c in range(b - a):  # every width-wide window: half its pixels agree, or half its valid ones
            s += agreeing[c]
            t += valid[c]
            if c >= m:
                s -= agreeing[c - m]
                t -= valid[c - m]
            if c >= m - 1:
                if 2 * s >= total or (min_valid >= 0 and t > 0 and t >= min_valid * total and 2 * s >= t):
                    hit = True
                    break
        out[i] = hit
    return out


@numba.njit(cache=True)
def _root(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@numba.njit(cache=True)
def cluster_labels(points, disparity, tol_px, tol_rel):
    """clusters.label_clusters by union-find: the connected components of the 8-neighbour links
    with |Δd| ≤ tol_px + tol_rel·max(d, d'), numbered 0… in the order of their first cell."""
    gi, gj = points.shape
    parent = np.arange(gi * gj)
    ta, tr = np.float32(tol_px), np.float32(tol_rel)
    for i in range(gi):
        for j in range(gj):
            if not points[i, j]:
                continue
            d = disparity[i, j]
            for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
                ni, nj = i + di, j + dj
                if ni >= gi or nj < 0 or nj >= gj or not points[ni, nj]:
                    continue
                nd = disparity[ni, nj]
                if abs(np.float32(d - nd)) <= np.float32(ta + np.float32(tr * max(d, nd))):
                    a, b = _root(parent, i * gj + j), _root(parent, ni * gj + nj)
                    if a < b:
                        parent[b] = a
                    elif b < a:
                        parent[a] = b
    out = np.full((gi, gj), -1, np.int32)
    dense = np.full(gi * gj, -1, np.int32)
    n = 0
    for i in range(gi):
        for j in range(gj):
            if points[i, j]:
                r = _root(parent, i * gj + j)
                if dense[r] < 0:
                    dense[r] = n
                    n += 1
                out[i, j] = dense[r]
    return out


@numba.njit(cache=True)
def hidden_behind_nearer(disparity, road_d, v_s, u_s, P, tol_px, pi, pj, alpha, margin_px, margin_rel):
    """visibility.hidden_behind_nearer, the same float32 steps: (n,) float64 for the patches
    (pi[k], pj[k]) with obstacle disparities alpha[k]. Each row is scanned rightwards from the
    patch only as far as a pixel could still cover one of its pixels (u' − d(u') ≥ u' − max d)."""
    h, w = disparity.shape
    n = pi.shape[0]
    out = np.zeros(n, np.float64)
    tol = np.float32(tol_px)
    d_max = np.float32(disparity.max()) if disparity.size else np.float32(0.0)
    for k in range(n):
        i, j = pi[k], pj[k]
        a = np.float32(alpha[k])
        lim = np.float32(a + np.float32(margin_px) + np.float32(margin_rel) * a)
        right = u_s[j] + P
        s = 0.0
        for p in range(P):
            r = v_s[i] + p
            if r >= h:
                continue
            # beyond this column no pixel (u' - d(u') >= u' - d_max) can reach the patch's last pixel
            stop = np.float32(right) - road_d[r] + d_max + np.float32(1.0)
            o = np.float32(np.inf)
            for u in range(right, w):
                if np.float32(u) >= stop or np.float32(u) - d_max >= o:
                    break
                d = disparity[r, u]
                if d > lim:
                    x = np.float32(np.float32(u) - d)
                    if x < o:
                        o = x
            s += _hidden_pixels(o, tol, road_d[r], u_s[j], P)
        out[k] = s / float(P * P)
    return out


_CUBIC_A = np.float32(-0.75)  # OpenCV's INTER_CUBIC kernel (cv2.remap samples float maps at their exact positions)


@numba.njit(cache=True, inline="always")
def _cubic_run(img, r, x, P, out, p):
    """out[p, :P] = img[r] at columns x … x + P − 1 (float32 x), sampled as cv2.remap INTER_CUBIC
    with BORDER_REPLICATE samples them (one fraction for the run: its weights are computed once)."""
    w = img.shape[1]
    x0 = int(np.floor(x))
    f = np.float32(x - np.float32(x0))
    a = _CUBIC_A
    f1 = np.float32(f + np.float32(1.0))
    g = np.float32(np.float32(1.0) - f)
    c0 = ((a * f1 - np.float32(5.0) * a) * f1 + np.float32(8.0) * a) * f1 - np.float32(4.0) * a
    c1 = ((a + np.float32(2.0)) * f - (a + np.float32(3.0))) * f * f + np.float32(1.0)
    c2 = ((a + np.float32(2.0)) * g - (a + np.float32(3.0))) * g * g + np.float32(1.0)
    c3 = np.float32(1.0) - c0 - c1 - c2
    if x0 >= 1 and x0 + P + 1 < w:  # no tap outside the row
        for q in range(P):
            b = x0 + q
            out[p, q] = c0 * img[r, b - 1] + c1 * img[r, b] + c2 * img[r, b + 1] + c3 * img[r, b + 2]
        return
    for q in range(P):
        b = x0 + q
        out[p, q] = (c0 * img[r, min(max(b - 1, 0), w - 1)] + c1 * img[r, min(max(b, 0), w - 1)]
                     + c2 * img[r, min(max(b + 1, 0), w - 1)] + c3 * img[r, min(max(b + 2, 0), w - 1)])


@numba.njit(cache=True, fastmath=_SUMS, inline="always")
def _gain_free(rc, er, win, P):
    """2‖R_c‖²(1 − ρ) of the zero-mean reference rc (energy er) against the window win (P, P)."""
    cr, s1, s2 = _moments(win, rc)
    n = float(P * P)
    ec = s2 - s1 * s1 / n
    rho = 0.0
    if ec > 1e-6:
        rho = cr / math.sqrt(max(er * ec, 1e-12))
    rho = min(max(rho, -1.0), 1.0)
    return np.float32(2.0 * er * (1.0 - rho))


@numba.njit(cache=True)
def reverse_points(left, right, v_s, u_s, P, alpha, d_row, deltas, sigma, model_sigma_px, min_texture_snr):
    """services.fpht.reverse's statistic of one channel per point (n,) float64, 0 where the right
    patch is untextured: the right patch R at α_o (cubic) explained by the left patch itself against
    the road plane's left windows at offsets ``deltas``; no (points, offsets, P, P) temporaries."""
    P = PATCH
    n = len(v_s)
    K = len(deltas)
    out = np.zeros(n)
    ref = np.empty((P, P), np.float32)
    win = np.empty((P, P), np.float32)
    cost = np.empty(K, np.float32)
    for i in range(n):
        v, u, a = v_s[i], u_s[i], alpha[i]
        x = np.float32(np.float32(u) - a)
        for p in range(P):
            _cubic_run(right, v + p, x, P, ref, p)
        mean = _total(ref) / float(P * P)
        for p in range(P):
            for q in range(P):
                ref[p, q] = np.float32(ref[p, q] - mean)
        er = _energy(ref)
        if er / (P * P) < min_texture_snr * sigma * sigma:
            continue
        own = left[v:v + P, u:u + P]
        ssd_o = _gain_free(ref, er, own, P)
        for k in range(K):
            for p in range(P):
                _cubic_run(left, v + p, np.float32(np.float32(x + d_row[i, p]) + deltas[k]), P, win, p)
            cost[k] = _gain_free(ref, er, win, P)
        grad2 = 0.0
        if model_sigma_px > 0:
            for p in range(P):
                for q in range(P - 2):
                    g = 0.5 * (np.float64(own[p, q + 2]) - np.float64(own[p, q]))
                    grad2 += g * g
            grad2 /= float(P * P)
        sigma_r2 = 2.0 * sigma * sigma + model_sigma_px * model_sigma_px * grad2
        _, ssd_f = _parabola(cost, K)
        out[i] = (np.float64(ssd_f) - np.float64(ssd_o)) / sigma_r2
    return out


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel with the argument types FPHT passes, on
    tiny inputs: a process calls this at start so that its first frame is not the one that waits
    for the compiler (several seconds without a cache)."""
    P = PATCH
    img = np.zeros((2 * P, 4 * P), np.float32)
    stack = np.zeros((8, 2 * P, 4 * P), np.float32)
    v_s, u_s = np.zeros(1, np.int64), np.full(1, P, np.int64)
    coarse_sweep(img, stack, 0, v_s, u_s, P, np.zeros((1, 1), np.float32), 0.1, 1, 1, np.float32(1.0),
                 np.zeros((1, 1), np.bool_))
    fine_stage(img, stack, 0, v_s, u_s, P, np.zeros(1, np.float32), np.zeros(1, np.float32),
               np.zeros((1, 1), np.float32), 0.25, 1)
    hidden_share(img, np.zeros(2 * P, np.float32), v_s, u_s, P, 1.0, tall_surface_mask(img, 1.0, 0.5, 0.02, np.inf))
    disparity_sums(img, v_s, u_s, P)
    one = np.zeros(1, np.int64)
    fit_boxes(one, one + 1, one, one, np.zeros(1, np.float32), img, 0.5, 0.02, 0.2, -1.0)
    tall_boxes(one, one + 1, one, np.zeros(1, np.float32), img, 1.0, 0.5, 0.02, 8, *TALL_TEST_SPAN, True, 0.3)
    hidden_behind_nearer(img, np.zeros(2 * P, np.float32), v_s, u_s, P, 0.5, np.zeros(1, np.int64),
                         np.zeros(1, np.int64), np.zeros(1, np.float32), 0.5, 0.05)
    cluster_labels(np.zeros((1, 1), np.bool_), np.zeros((1, 1), np.float32), 1.5, 0.1)
    reverse_points(img, img, v_s, u_s, P, np.zeros(1, np.float32), np.zeros((1, P), np.float32),
                   np.zeros(3, np.float32), 1.0, 0.1, 1.0)

