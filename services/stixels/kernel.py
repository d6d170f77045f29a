"""The column dynamic program of the Stixel World, compiled with numba.

Every band of cells (bottom to top, see :mod:`services.stixels.cells`) is cut into segments of
class ground (0), object (1) or sky (2) minimising

    Σ_segments [ data(segment) + semantic(segment) + segment_cost ] + Σ_transitions prior(lower → upper)

* ground: each valid cell ~ outlier mixture around the road disparity of its row (σ grows with d);
* object: each valid cell ~ outlier mixture around one disparity ``f`` per segment, ``f`` = the
  mean of its valid cells; its cost comes from a per-band table of cumulative costs over a grid of
  ``f`` (linear interpolation between bins), so a segment costs O(1) and the band O(n²);
* sky: each valid cell ~ outlier mixture around 0; invalid cells are likelier on the sky
  (``p_invalid_sky``) than elsewhere (``p_invalid``), which is how an unmatched sky wins; below
  the road's horizon every sky cell pays ``sky_below_horizon_cost`` (a long run of unmatched road
  is not sky);
* priors: ground cannot follow ground, nothing follows the sky (it reaches the top), ground exists
  only below the road's horizon; gravity (an object on ground sits at the road's disparity:
  floating costs ``gravity_cost``, sinking ``below_ground_cost``); ordering (what is above an
  object is not nearer than it: ``order_cost``).

An object state carries the ``f`` of its best segment so the next transition can price ordering and
gravity without enlarging the state (the usual approximation of the exact model).
"""

from __future__ import annotations

import math

import numba
import numpy as np

GROUND, OBJECT, SKY = 0, 1, 2
INF = 1e30


@numba.njit(cache=True)
def _mixture_cost(x, sigma, p_out, uniform):
    """−log(p_out·U + (1 − p_out)·N(x; 0, σ²))."""
    g = math.exp(-0.5 * (x / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    return -math.log(p_out * uniform + (1.0 - p_out) * g)


@numba.njit(cache=True, fastmath=True)
def _cell_sums(dcell, road, sem, use_sem, sigma, road_rel, p_out, uniform, p_inv, p_inv_sky, step, sky_low):
    """Prefix sums over cells (index k + 1 holds the sum of cells 0..k) of the valid disparities,
    the valid count, the ground and sky costs, the cells without road and the three semantic
    costs; and the largest disparity of the band (at least ``step``)."""
    n = dcell.shape[0]
    c_inv = -math.log(p_inv)
    c_val = -math.log(1.0 - p_inv)
    c_inv_sky = -math.log(p_inv_sky)
    c_val_sky = -math.log(1.0 - p_inv_sky)
    sv = np.zeros(n + 1)
    nv = np.zeros(n + 1)
    gc = np.zeros(n + 1)
    sc = np.zeros(n + 1)
    nog = np.zeros(n + 1)  # cells where no road exists (ground forbidden)
    sf = np.zeros(n + 1)
    so = np.zeros(n + 1)
    sb = np.zeros(n + 1)
    dmax_band = step
    for k in range(n):
        d = dcell[k]
        valid = d > 0.0
        sv[k + 1] = sv[k] + (d if valid else 0.0)
        nv[k + 1] = nv[k] + (1.0 if valid else 0.0)
        if valid and d > dmax_band:
            dmax_band = d
        r = road[k]
        nog[k + 1] = nog[k] + (1.0 if r <= 0.0 else 0.0)
        if valid:
            sg = math.sqrt(sigma * sigma + (road_rel * r) ** 2)
            gc[k + 1] = gc[k] + c_val + _mixture_cost(d - r, sg, p_out, uniform)
            sc[k + 1] = sc[k] + c_val_sky + _mixture_cost(d, sigma, p_out, uniform)
        else:
            gc[k + 1] = gc[k] + c_inv
            sc[k + 1] = sc[k] + c_inv_sky
        if r > 0.0:
            sc[k + 1] += sky_low  # sky where the road is expected: only if nothing else fits
        if use_sem:
            sf[k + 1] = sf[k] + sem[0, k]
            so[k + 1] = so[k] + sem[1, k]
            sb[k + 1] = sb[k] + sem[2, k]
    return sv, nv, gc, sc, nog, sf, so, sb, dmax_band


@numba.njit(cache=True, fastmath=True)
def _object_table(dcell, sigma, p_out, uniform, p_inv, step, dmax_band):
    """Cumulative object costs over a grid of ``f``, transposed: ``oct_[b, k + 1]`` =
    Σ_{cells ≤ k} cost(cell | f = b·step)."""
    n = dcell.shape[0]
    c_inv = -math.log(p_inv)
    c_val = -math.log(1.0 - p_inv)
    nb = int(dmax_band / step) + 3
    far = _mixture_cost(1e3, sigma, p_out, uniform)
    ts = 0.02 * sigma
    ntab = int(8.0 * sigma / ts) + 1
    tab = np.empty(ntab)
    for j in range(ntab):
        tab[j] = _mixture_cost(j * ts, sigma, p_out, uniform) - far
    reach = int(8.0 * sigma / step) + 1
    oc = np.zeros((n + 1, nb), np.float32)  # float32: the table stays in cache; 1e-4 nats at worst
    for k in range(n):
        d = dcell[k]
        if d > 0.0:
            base = c_val + far
            for b in range(nb):
                oc[k + 1, b] = oc[k, b] + base
            bc = int(d / step)
            for b in range(max(0, bc - reach), min(nb, bc + reach + 2)):
                j = int(abs(d - b * step) / ts + 0.5)
                if j < ntab:
                    oc[k + 1, b] += tab[j]
        else:
            for b in range(nb):
                oc[k + 1, b] = oc[k, b] + c_inv
    # transposed so that the inner loop (over the segment's bottom cell) reads nearly in order
    return np.ascontiguousarray(oc.T)


@numba.njit(cache=True)
def _unmatched_top(dcell, road, sem, use_sem):
    """Start of the top run of invalid cells without road (unmatched rows above the horizon) where
    the heat map, if any, does not favour obstacle over background.

    No optimal segmentation lets a segment end inside it below the top. An object reaching into it
    pays p_invalid per cell where a sky segment pays p_invalid_sky > p_invalid, its semantic cost
    grows by at least the sky's there, and ground cannot be there; so states ending inside the run
    are skipped (exact).
    """
    run = dcell.shape[0]
    while run > 0 and dcell[run - 1] <= 0.0 and road[run - 1] <= 0.0 and (
            not use_sem or sem[1, run - 1] >= sem[2, run - 1]):
        run -= 1
    return run


@numba.njit(cache=True, fastmath=True)
def _best_object(kt, sv, nv, so, sb, use_sem, oct_, road, best_g, best_o, fobj, c_inv, step, seg_cost,
                 grav_cost, below_cost, grav_tol, order_cost, order_tol):
    """Best object segment ending at cell ``kt``: (cost, bottom cell, class below, its ``f``)."""
    sv_t, nv_t, so_t, sb_t = sv[kt + 1], nv[kt + 1], so[kt + 1], sb[kt + 1]
    row_t = oct_[:, kt + 1]
    o_best, o_kb, o_prev, o_f = INF, 0, -1, -1.0
    for kb in range(kt + 1):
        j = kb - 1
        cnt = nv_t - nv[kb]
        if cnt > 0.0:
            f = (sv_t - sv[kb]) / cnt
            fb = f / step
            b0 = int(fb)
            t = fb - b0
            co = (1.0 - t) * (row_t[b0] - oct_[b0, kb]) + t * (row_t[b0 + 1] - oct_[b0 + 1, kb])
        else:
            f = -1.0
            co = (kt + 1 - kb) * c_inv
        if use_sem:
            co += min(so_t - so[kb], sb_t - sb[kb])
        co += seg_cost
        if kb == 0:
            cand = co
            prev = -1
        else:
            pg = best_g[j]
            po = best_o[j]
            if f >= 0.0:
                rg = road[j]
                if f < rg - grav_tol:
                    pg += grav_cost
                elif f > rg + grav_tol:
                    pg += below_cost
                if fobj[j] >= 0.0 and f > fobj[j] + order_tol:
                    po += order_cost
            if pg <= po:
                cand = co + pg
                prev = GROUND
            else:
                cand = co + po
                prev = OBJECT
        if cand < o_best:
            o_best, o_kb, o_prev, o_f = cand, kb, prev, f
    return o_best, o_kb, o_prev, o_f


@numba.njit(cache=True, fastmath=True)
def _best_ground(kt, gc, sf, sb, use_sem, road, best_o, fobj, seg_cost, order_cost, order_tol):
    """Best ground segment ending at cell ``kt``: (cost, bottom cell, class below). Ground cannot
    follow ground: it starts at the bottom or on an object."""
    gc_t, sf_t, sb_t = gc[kt + 1], sf[kt + 1], sb[kt + 1]
    g_best, g_kb, g_prev = INF, 0, -1
    for kb in range(kt + 1):
        j = kb - 1
        cg = gc_t - gc[kb] + seg_cost
        if use_sem:
            cg += min(sf_t - sf[kb], sb_t - sb[kb])
        if kb == 0:
            cand = cg
            prev = -1
        else:
            po = best_o[j]
            if fobj[j] >= 0.0 and road[kb] > fobj[j] + order_tol:
                po += order_cost
            cand = cg + po
            prev = OBJECT
        if cand < g_best:
            g_best, g_kb, g_prev = cand, kb, prev
    return g_best, g_kb, g_prev


@numba.njit(cache=True)
def _best_sky(n, sc, sb, use_sem, seg_cost, best, arg_kb, arg_prev):
    """The sky reaches the top of the band: the best segment ending at ``n - 1``, into row n - 1."""
    kt = n - 1
    for kb in range(n):
        cs = sc[n] - sc[kb] + seg_cost
        if use_sem:
            cs += sb[n] - sb[kb]
        if kb == 0:
            cand = cs
            prev = -1
        else:
            j = kb - 1
            if best[j, GROUND] <= best[j, OBJECT]:
                cand = cs + best[j, GROUND]
                prev = GROUND
            else:
                cand = cs + best[j, OBJECT]
                prev = OBJECT
        if cand < best[kt, SKY]:
            best[kt, SKY] = cand
            arg_kb[kt, SKY] = kb
            arg_prev[kt, SKY] = prev


@numba.njit(cache=True)
def _segment_label(cls, kb, kt, sf, so, sb):
    """Semantic label of a segment: its class's label, or background where that costs less."""
    if cls == GROUND:
        return 0 if sf[kt + 1] - sf[kb] <= sb[kt + 1] - sb[kb] else 2
    if cls == OBJECT:
        return 1 if so[kt + 1] - so[kb] <= sb[kt + 1] - sb[kb] else 2
    return 2


@numba.njit(cache=True)
def _backtrack(dcell, sv, nv, sf, so, sb, use_sem, sigma, best, arg_kb, arg_prev, fobj,
               out_kb, out_kt, out_cls, out_f, out_sem, out_inl):
    """Follows the best segmentation from the top down into the ``out_*`` rows; returns the count."""
    kt = dcell.shape[0] - 1
    cls = GROUND
    for c in (OBJECT, SKY):
        if best[kt, c] < best[kt, cls]:
            cls = c
    m = 0
    while kt >= 0:
        kb = arg_kb[kt, cls]
        out_kb[m] = kb
        out_kt[m] = kt
        out_cls[m] = cls
        cnt = nv[kt + 1] - nv[kb]
        if cls == OBJECT:
            f = fobj[kt]
        elif cls == GROUND:
            f = (sv[kt + 1] - sv[kb]) / cnt if cnt > 0 else -1.0
        else:
            f = 0.0
        out_f[m] = f
        inl = 0.0
        if cls == OBJECT and cnt > 0:
            for k in range(kb, kt + 1):
                if dcell[k] > 0.0 and abs(dcell[k] - f) <= 2.0 * sigma:
                    inl += 1.0
            inl /= cnt
        out_inl[m] = inl
        out_sem[m] = _segment_label(cls, kb, kt, sf, so, sb) if use_sem else -1
        m += 1
        nxt = arg_prev[kt, cls]
        kt = kb - 1
        cls = nxt
    return m


@numba.njit(cache=True)
def _reverse(m, out_kb, out_kt, out_cls, out_f, out_sem, out_inl):
    """The first ``m`` rows of every ``out_*`` array in reverse order (top-down to bottom-up)."""
    for i in range(m // 2):
        a = m - 1 - i
        out_kb[i], out_kb[a] = out_kb[a], out_kb[i]
        out_kt[i], out_kt[a] = out_kt[a], out_kt[i]
        out_cls[i], out_cls[a] = out_cls[a], out_cls[i]
        out_f[i], out_f[a] = out_f[a], out_f[i]
        out_sem[i], out_sem[a] = out_sem[a], out_sem[i]
        out_inl[i], out_inl[a] = out_inl[a], out_inl[i]


@numba.njit(cache=True, fastmath=True)
def _band(dcell, road, sem, use_sem, params, out_kb, out_kt, out_cls, out_f, out_sem, out_inl):
    """Segments one band; writes them bottom-up into the ``out_*`` rows and returns their count."""
    (sigma, road_rel, p_out, dmax, p_inv, p_inv_sky, step, seg_cost, grav_cost, below_cost,
     grav_tol, order_cost, order_tol, sky_low) = params
    n = dcell.shape[0]
    uniform = 1.0 / dmax
    c_inv = -math.log(p_inv)
    sv, nv, gc, sc, nog, sf, so, sb, dmax_band = _cell_sums(
        dcell, road, sem, use_sem, sigma, road_rel, p_out, uniform, p_inv, p_inv_sky, step, sky_low)
    oct_ = _object_table(dcell, sigma, p_out, uniform, p_inv, step, dmax_band)

    best = np.full((n, 3), INF)
    arg_kb = np.zeros((n, 3), np.int32)
    arg_prev = np.full((n, 3), -1, np.int32)
    fobj = np.full(n, -1.0)
    best_g = np.full(n, INF)  # 1-D copies of best[:, GROUND] / best[:, OBJECT] for the inner loop
    best_o = np.full(n, INF)
    run = _unmatched_top(dcell, road, sem, use_sem)
    for kt in range(n):
        if run <= kt < n - 1:
            continue
        o_best, o_kb, o_prev, o_f = _best_object(kt, sv, nv, so, sb, use_sem, oct_, road, best_g, best_o, fobj,
                                                 c_inv, step, seg_cost, grav_cost, below_cost, grav_tol,
                                                 order_cost, order_tol)
        g_best, g_kb, g_prev = INF, 0, -1
        if nog[kt + 1] == 0.0:  # all cells up to kt have a road
            g_best, g_kb, g_prev = _best_ground(kt, gc, sf, sb, use_sem, road, best_o, fobj, seg_cost,
                                                order_cost, order_tol)
        best[kt, OBJECT], arg_kb[kt, OBJECT], arg_prev[kt, OBJECT], fobj[kt] = o_best, o_kb, o_prev, o_f
        best[kt, GROUND], arg_kb[kt, GROUND], arg_prev[kt, GROUND] = g_best, g_kb, g_prev
        best_o[kt], best_g[kt] = o_best, g_best
    _best_sky(n, sc, sb, use_sem, seg_cost, best, arg_kb, arg_prev)
    m = _backtrack(dcell, sv, nv, sf, so, sb, use_sem, sigma, best, arg_kb, arg_prev, fobj,
                   out_kb, out_kt, out_cls, out_f, out_sem, out_inl)
    _reverse(m, out_kb, out_kt, out_cls, out_f, out_sem, out_inl)
    return m


@numba.njit(cache=True)
def segment_bands(dcells, road, sem, use_sem, params):
    """All bands: ``dcells`` (bands, n) float32, ``road`` (n,) per cell, ``sem`` (3, bands, n) costs.

    Serial on purpose: on shared cores (the pipeline's other stages, other processes) a parallel
    loop over bands spent more time waiting than it saved (measured: 1 thread 63 ms wall, 31 ms CPU;
    2 threads 110 ms wall, 49 ms CPU per 1024 × 512 frame on this 2-core machine under load).

    Returns per band (bands, n) arrays of segment bottom cell, top cell, class, disparity, semantic
    label (−1 without semantics) and inlier share, and (bands,) segment counts.
    """
    ncols, n = dcells.shape
    kb = np.zeros((ncols, n), np.int32)
    kt = np.zeros((ncols, n), np.int32)
    cl = np.zeros((ncols, n), np.int8)
    ff = np.zeros((ncols, n), np.float32)
    sl = np.zeros((ncols, n), np.int8)
    inl = np.zeros((ncols, n), np.float32)
    counts = np.zeros(ncols, np.int32)
    for c in range(ncols):
        counts[c] = _band(dcells[c], road, sem[:, c, :], use_sem, params,
                          kb[c], kt[c], cl[c], ff[c], sl[c], inl[c])
    return kb, kt, cl, ff, sl, inl, counts
