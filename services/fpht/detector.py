"""FPHT obstacle detection as a pure function: stereo pair + SGM disparity → FPHT stixel columns.

Pipeline (services/fpht/MODEL.md): grey + resize to the disparity's size → patch grid below the
horizon → per-patch initial disparity (SGM mean, else the flat road) → both planar hypotheses
optimised on the intensities (:mod:`services.fpht.hypotheses`) → points with T > γ → clusters →
stixels. SGM only initialises the search; the decision is a test on image intensities.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Literal

import cv2
import numpy as np

from proto.messages import CHANNEL_FPHT, CameraModel
from services.common.bands import TALL_TEST_SPAN
from services.common.geometry import depth_m, horizon_row, metric_height_m, road_disparity, road_slant
from services.common.stixels import concat, count, make_columns, overlap_fraction, select
from services.fpht import kernels
from services.fpht.chroma import add_channel, chroma_pairs
from services.fpht.clusters import label_clusters
from services.fpht.config import FphtConfig
from services.fpht.evidence import evidence_column
from services.fpht.hypotheses import Grid, PatchStats, integral_sums, make_grid, patch_statistics, prepare
from services.fpht.reverse import Channel, reverse_statistic
from services.fpht.visibility import hidden_behind_nearer, hidden_share, tall_share, tall_surface_mask
from services.stereo.sgm import pair_to_grey, resize_to


def _valid_sums(disparity: np.ndarray, grid: Grid, compiled: bool) -> tuple[np.ndarray, np.ndarray]:
    """(Gi, Gj) float32 sums of the valid (> 0) disparities in each patch and their number."""
    if compiled:
        return kernels.disparity_sums(np.ascontiguousarray(disparity, np.float32), grid.v_s.astype(np.int64),
                                      grid.u_s.astype(np.int64), grid.size)
    top = int(grid.v_s.min(initial=0))
    d = disparity[top:]
    valid = d > 0
    dsum = integral_sums(cv2.integral(np.where(valid, d, 0.0).astype(np.float32), sdepth=cv2.CV_64F), grid, top)
    return dsum, integral_sums(cv2.integral(valid.astype(np.uint8)), grid, top)


def initial_disparity(disparity: np.ndarray, grid: Grid, camera: CameraModel, min_valid: float,
                      compiled: bool = True, sums: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(Gi, Gj) px: mean valid SGM disparity inside each patch, the flat road's where too few are valid.

    ``sums``: the patches' :func:`_valid_sums`, when already known.
    """
    P = grid.size
    dsum, n = _valid_sums(disparity, grid, compiled) if sums is None else sums
    road = np.maximum(road_disparity(grid.v_c, camera), 0.0).astype(np.float32)[:, None]
    ok = n >= max(min_valid * P * P, 1.0)
    return np.where(ok, dsum / np.maximum(n, 1), road).astype(np.float32)


def sgm_valid_share(disparity: np.ndarray, grid: Grid, compiled: bool = True,
                    sums: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(Gi, Gj): share of each patch where SGM has a value (its left-right check passed)."""
    if sums is not None:
        return sums[1] / float(grid.size ** 2)
    if compiled:
        return _valid_sums(disparity, grid, True)[1] / float(grid.size ** 2)
    top = int(grid.v_s.min(initial=0))
    return integral_sums(cv2.integral((disparity[top:] > 0).astype(np.uint8)), grid, top) / float(grid.size ** 2)


def inclined_slants(camera: CameraModel, max_inclination_rad: float, samples: int):
    """Free-space slants for road planes inclined by up to ±max_inclination_rad, per patch depth.

    A road plane that rises by angle φ from a point at depth Z = fx·B/α passes H + Z·tan φ
    below the camera, so its disparity slant is Δd·H / (H + Z·tan φ) (Δd: the flat road's).
    Far away a gentle grade therefore changes the slant a lot: a sag flattens it towards the
    fronto-parallel obstacle, a crest steepens it. Returns a function α (N,) → list of slants.
    """
    flat = road_slant(camera)
    fb = camera.fx * camera.baseline_m
    h = camera.height_m
    phis = np.linspace(-max_inclination_rad, max_inclination_rad, samples) if samples > 1 else np.zeros(1)

    def slants(alpha: np.ndarray) -> list[np.ndarray]:
        z = fb / np.maximum(alpha, 0.25)
        out = []
        for phi in phis:
            denom = np.maximum(h + z * np.tan(phi), 0.25 * h)  # steeper than 4× flat: the road is out of view
            out.append((flat * h / denom).astype(np.float32))
        return out

    return slants


def prepare_images(left: np.ndarray, right: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Input pair (any size, RGB or grey, 8/16 bit) → float32 grey pair of ``shape`` (h, w)."""
    gl, gr = pair_to_grey(left, right)
    h, w = shape
    return (resize_to(gl, w, h).astype(np.float32), resize_to(gr, w, h).astype(np.float32))


def road_row(distance_m: float, camera: CameraModel) -> float:
    """Image row where the flat road is ``distance_m`` away (inverse of geometry.road_disparity)."""
    d = camera.fx * camera.baseline_m / distance_m
    c, s = np.cos(camera.pitch_rad), np.sin(camera.pitch_rad)
    return float(camera.v0 + (d * camera.height_m / camera.baseline_m * camera.fy / camera.fx - camera.fy * s) / c)


def search_rows(camera: CameraModel, cfg: FphtConfig) -> tuple[float, float]:
    """Rows the patch grid covers: obstacles of the spec (up to max_obstacle_height_m tall, between
    min_distance_m and max_distance_m) on a road near the camera's; the last row is a patch's bottom."""
    far = road_row(cfg.max_distance_m, camera) - cfg.max_obstacle_height_m * camera.fy / cfg.max_distance_m
    first = max(horizon_row(camera) + cfg.horizon_margin_px, far - cfg.patch_size_px)
    last = road_row(cfg.min_distance_m, camera) + cfg.patch_size_px / 2
    return first, last


def patch_grid(shape: tuple[int, int], camera: CameraModel, cfg: FphtConfig) -> Grid:
    """The patch grid of an image of ``shape`` (h, w): the search rows, all columns."""
    first, last = search_rows(camera, cfg)
    return make_grid(shape[0], shape[1], first, cfg.patch_size_px, cfg.stride_v_px, cfg.stride_u_px, last)


def _refine_above(cfg: FphtConfig) -> float | None:
    if not cfg.second_stage:
        return float("inf")
    return None if cfg.refine_margin is None else cfg.gamma - cfg.refine_margin


def evaluate_patches(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, camera: CameraModel,
                     cfg: FphtConfig, sums: tuple[np.ndarray, np.ndarray] | None = None,
                     skip: np.ndarray | None = None,
                     chroma: list[tuple[np.ndarray, np.ndarray]] | None = None
                     ) -> tuple[Grid, PatchStats, int, list[Channel]]:
    """Grid, per-patch statistics, the number of patches tested in a chroma channel and, with
    ``cfg.reverse_test``, each channel's blurred images and σ for it (grey first; services.fpht.reverse).

    ``left``, ``right``: grey float32 images already at the disparity's size; ``chroma``: further
    (left, right) channel pairs of the same size (services.fpht.chroma.opponent_channels), each
    tested like the grey pair, their statistics added (services.fpht.chroma.add_channel).
    ``sums``: :func:`_valid_sums` on this grid (:func:`patch_grid`), when the caller has them.
    ``skip``: (Gi, Gj) bool, patches not to test (:func:`on_tall_patches`).
    """
    grid = patch_grid(disparity.shape, camera, cfg)
    skip = np.zeros(grid.shape, bool) if skip is None else skip
    alpha0 = initial_disparity(disparity, grid, camera, cfg.init_valid_fraction, cfg.compiled, sums)
    if len(grid.v_s) == 0 or len(grid.u_s) == 0:
        return grid, _empty_stats(grid, alpha0), 0, []
    stats, ch = _evaluate_channel(left, right, grid, alpha0, camera, cfg, skip)
    channels = [ch] if ch is not None else []
    chroma_tested = np.zeros(grid.shape, bool)
    for cl, cr in chroma or ():
        st, ch = _evaluate_channel(cl, cr, grid, alpha0, camera, cfg, skip)
        if ch is not None:
            channels.append(ch)
        chroma_tested |= st.valid
        stats = add_channel(stats, st)
    return grid, stats, int(chroma_tested.sum()), channels


def _evaluate_channel(left: np.ndarray, right: np.ndarray, grid: Grid, alpha0: np.ndarray, camera: CameraModel,
                      cfg: FphtConfig, skip: np.ndarray) -> tuple[PatchStats, Channel | None]:
    """Per-patch statistics of one channel pair (float32, at the disparity's size) on a non-empty
    ``grid`` (:func:`patch_grid`) from the initial disparities ``alpha0``.

    With ``cfg.interleave`` the grid's even columns are tested first; the odd columns only in
    the grid rows and beside the columns where an even-column patch is a candidate (first-stage
    T > γ − refine_margin). Untested patches are left out (valid False, T = 0). Obstacles span
    several patches, so this halves the work on a frame with few candidates and loses little.
    Where the even columns alone overlap (2·stride < patch: the far band's 2 px grid) an odd
    patch is swept only if it 8-neighbours a candidate.
    ``skip``: (Gi, Gj) bool, patches not to test (:func:`on_tall_patches`).
    Returns the statistics and, with ``cfg.reverse_test``, the channel's blurred images and σ for
    the reverse test (else None: nothing is kept for it).
    """
    prepared = prepare(left, right, int(grid.v_s.min()), presmooth_sigma=cfg.presmooth_sigma_px,
                       phases=cfg.subpixel_phases, interpolation=cfg.interpolation, sigma=cfg.noise_sigma,
                       sigma_min=cfg.noise_sigma_min)
    kw = dict(radius=cfg.sweep_radius_px, radius_free=cfg.sweep_radius_free_px, min_texture_snr=cfg.min_texture_snr,
              model_sigma_px=cfg.model_sigma_px, fine_step=cfg.fine_step_px, fine_half=cfg.fine_half_steps,
              refine_above=_refine_above(cfg), prepared=prepared, compiled=cfg.compiled,
              free_slants=inclined_slants(camera, np.deg2rad(cfg.free_inclination_max_deg),
                                          cfg.free_inclination_samples))
    slant = cfg.slant_scale * road_slant(camera)
    channel = Channel.of(prepared) if cfg.reverse_test or cfg.edge_strip != "off" else None
    if not cfg.interleave or len(grid.u_s) < 3:
        return patch_statistics(left, right, grid, alpha0, slant, skip=skip, **kw), channel
    even = Grid(grid.v_s, grid.u_s[::2], grid.size)
    st_even = patch_statistics(left, right, even, alpha0[:, ::2], slant, skip=skip[:, ::2], **kw)
    out = _empty_stats(grid, alpha0, st_even.sigma)
    _put(out, st_even, slice(None), slice(None, None, 2))
    margin = cfg.refine_margin if cfg.refine_margin is not None else 0.0
    cand = st_even.valid & (st_even.t > cfg.gamma - margin)
    # one pass over the odd columns beside candidates in the rows with candidates (splitting it
    # into bands of rows tests fewer patches but measured slower: each call has fixed costs)
    rows = np.flatnonzero(cand.any(axis=1))
    ce = np.flatnonzero(cand.any(axis=0))  # even-column indices with a candidate
    odd = np.union1d(2 * ce - 1, 2 * ce + 1)
    odd = odd[(odd >= 0) & (odd < len(grid.u_s))]
    if len(rows) and len(odd):
        odd_skip = skip
        if 2 * cfg.stride_u_px < grid.size:
            # the even columns alone already overlap (the far band's 2 px grid): the odd ones only
            # shift patches that are tested anyway, so they are swept only beside a candidate
            odd_skip = skip | ~_beside(cand, grid.shape)
        st_odd = patch_statistics(left, right, Grid(grid.v_s[rows], grid.u_s[odd], grid.size),
                                  alpha0[np.ix_(rows, odd)], slant, skip=odd_skip[np.ix_(rows, odd)], **kw)
        _put(out, st_odd, rows, odd)
    return out, channel


def _beside(cand_even: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(Gi, Gj) bool: the cells 8-neighbouring a candidate, ``cand_even`` being the even columns' (Gi, ⌈Gj/2⌉)."""
    c = np.zeros(shape, np.uint8)
    c[:, ::2] = cand_even
    return cv2.dilate(c, np.ones((3, 3), np.uint8)).astype(bool)  # outside the grid counts as no candidate


_STAT_FIELDS = ("t", "ssd_f", "ssd_o", "alpha_f", "alpha_o", "energy", "valid", "sigma_r2")


def _empty_stats(grid: Grid, alpha0: np.ndarray, sigma: float = 1.0) -> PatchStats:
    z = np.zeros(grid.shape, np.float32)
    return PatchStats(t=z.copy(), ssd_f=z.copy(), ssd_o=z.copy(), alpha_f=alpha0.copy(), alpha_o=alpha0.copy(),
                      energy=z.copy(), valid=np.zeros(grid.shape, bool), sigma=sigma, sigma_r2=np.ones_like(z))


def _put(dst: PatchStats, src: PatchStats, rows, cols) -> None:
    """Write the statistics of a sub-grid into the full grid's arrays at (rows × cols)."""
    idx = np.ix_(rows, cols) if not isinstance(rows, slice) else (rows, cols)
    for name in _STAT_FIELDS:
        getattr(dst, name)[idx] = getattr(src, name)


def obstacle_points(stats: PatchStats, cfg: FphtConfig) -> np.ndarray:
    """(Gi, Gj) bool: tested patches whose statistic exceeds γ with a plausible disparity.

    The obstacle plane must also explain the patch (SSD_o per pixel at most max_fit_ratio · σ_r²):
    where neither plane fits (occlusion edges, things visible to one camera only) the ratio of
    two bad fits decides nothing.
    """
    fit_o = stats.ssd_o / (stats.sigma_r2 * stats.energy.dtype.type(cfg.patch_size_px ** 2))
    return stats.valid & (stats.t > cfg.gamma) & (stats.alpha_o >= cfg.min_disparity_px) & (fit_o <= cfg.max_fit_ratio)


def fit_to_disparity(u: np.ndarray, width: np.ndarray, v_top: np.ndarray, v_bot: np.ndarray, disp: np.ndarray,
                     disparity: np.ndarray, tol_px: float, tol_rel: float, min_share: float,
                     drop_share: float | None = None, compiled: bool = True):
    """Shrink each stixel rectangle to the rows and columns where SGM agrees with its disparity.

    A patch that straddles a vertical surface and the road beside or below it reports its point
    at the patch centre, which may lie on the road; the SGM pixels at the obstacle's own disparity
    say where the surface is. Rows (then columns) where at least half the pixels agree within
    tol_px + tol_rel·d are kept. A stixel with fewer than ``min_share`` agreeing pixels (an
    obstacle SGM smoothed away) keeps its rectangle, unless ``drop_share`` is set and SGM is
    valid on at least that share of it: then SGM contradicts the point and the stixel is dropped.
    All arrays (n,); returns new copies and a (n,) keep mask. ``compiled``: the numba loop
    (services.fpht.kernels.fit_boxes), the same result.
    """
    if compiled:
        return kernels.fit_boxes(*(np.asarray(a, np.int64) for a in (u, width, v_top, v_bot)),
                                 np.ascontiguousarray(disp, np.float32), np.ascontiguousarray(disparity, np.float32),
                                 tol_px, tol_rel, min_share, -1.0 if drop_share is None else drop_share)
    u, width, v_top, v_bot = (np.array(a, dtype=np.int64, copy=True) for a in (u, width, v_top, v_bot))
    keep = np.ones(len(u), bool)
    for i in range(len(u)):
        d = np.float32(disp[i])
        win = disparity[v_top[i]:v_bot[i] + 1, u[i]:u[i] + width[i]]
        agree = np.abs(win - d) <= np.float32(tol_px) + np.float32(tol_rel) * d
        if agree.sum() < max(min_share * win.size, 1):
            if drop_share is not None and (win > 0).mean() >= drop_share:
                keep[i] = False
            continue
        rows = np.flatnonzero(2 * agree.sum(axis=1) >= agree.shape[1])  # at least half agree
        if len(rows) == 0:
            rows = np.flatnonzero(agree.any(axis=1))
        cols_ok = 2 * agree[rows[0]:rows[-1] + 1].sum(axis=0) >= rows[-1] - rows[0] + 1
        cols = np.flatnonzero(cols_ok) if cols_ok.any() else np.flatnonzero(agree.any(axis=0))
        v_top[i], v_bot[i] = v_top[i] + rows[0], v_top[i] + rows[-1]
        u[i], width[i] = u[i] + cols[0], cols[-1] - cols[0] + 1
    return u, width, v_top, v_bot, keep


def on_tall_surface(u: np.ndarray, width: np.ndarray, v_bot: np.ndarray, disp: np.ndarray, disparity: np.ndarray,
                    camera: CameraModel, max_height_m: float, tol_px: float, tol_rel: float,
                    reach_px: int = 0, compiled: bool = True, nearer: bool = False,
                    min_valid_share: float | None = None) -> np.ndarray:
    """(n,) bool: stixels whose surface SGM sees rising higher than ``max_height_m`` above their foot.

    Lost cargo is at most max_height_m tall. A vertical surface that SGM still finds at the
    stixel's disparity in the rows from 1.1 to 1.6 × that height above the stixel's lowest row
    (services.common.bands.TALL_TEST_SPAN)
    (on at least half of the stixel's columns' pixels there) is a car, a wall or a post: the
    points on its lower edge and its wheels are real vertical surfaces, but not obstacles on the
    road. Where those rows are outside the image the stixel is not judged (False).

    ``reach_px`` also tries the stixel's window shifted by up to that many columns either way:
    a patch straddling a car's edge matches the car's disparity (the car's side of the patch
    carries the texture), so patch tests fatten the car by up to a patch onto the road beside
    it, where the rows above are not the car. ``compiled``: the numba loop
    (services.fpht.kernels.tall_boxes), the same result.

    ``min_valid_share``: a window in which SGM has values on at least this share of the pixels
    also counts when half of *those* agree. SGM has no values on the untextured body of a car,
    and the pixels it has say what is there; open road above a piece of cargo is textured and
    farther than the cargo.
    """
    rows_per_px = camera.fy * max_height_m / (camera.fx * camera.baseline_m)  # rows of max_height_m per px of d
    lo, hi = TALL_TEST_SPAN
    if compiled:
        return kernels.tall_boxes(np.asarray(u, np.int64), np.asarray(width, np.int64), np.asarray(v_bot, np.int64),
                                  np.ascontiguousarray(disp, np.float32), np.ascontiguousarray(disparity, np.float32),
                                  rows_per_px, tol_px, tol_rel, int(reach_px), lo, hi, nearer,
                                  -1.0 if min_valid_share is None else float(min_valid_share))
    tall = np.zeros(len(u), bool)
    w_img = disparity.shape[1]
    for i in range(len(u)):
        d = np.float32(disp[i])
        rows = rows_per_px * float(d)
        v0, v1 = int(np.floor(float(v_bot[i]) - hi * rows)), int(np.ceil(float(v_bot[i]) - lo * rows))
        if v0 < 0 or v1 <= v0:
            continue
        a, b = max(int(u[i]) - reach_px, 0), min(int(u[i] + width[i]) + reach_px, w_img)
        n = min(int(width[i]), b - a)
        if n < 1:
            continue
        win = disparity[v0:v1, a:b]
        e = win - d
        tol = np.float32(tol_px) + np.float32(tol_rel) * d
        agree = (np.abs(e) <= tol) | (nearer & (e > tol))
        ones = np.ones(n, np.int64)
        agreeing = np.convolve(agree.sum(axis=0), ones, mode="valid")  # every width-wide window
        total = n * (v1 - v0)
        hit = 2 * agreeing >= total  # agreeing on half its pixels
        if min_valid_share is not None:
            valid = np.convolve((win > 0).sum(axis=0), ones, mode="valid")
            hit |= (valid > 0) & (valid >= min_valid_share * total) & (2 * agreeing >= valid)
        tall[i] = bool(hit.any())
    return tall


def _kept_points(points: np.ndarray, stats: PatchStats, cfg: FphtConfig):
    """(rows, cols, cluster label) of the obstacle points in clusters large and confident enough."""
    labels = label_clusters(points, stats.alpha_o, cfg.cluster_disparity_tol_px, cfg.cluster_disparity_tol_rel,
                            cfg.compiled)
    if labels.max(initial=-1) < 0:
        return None
    ii, jj = np.nonzero(labels >= 0)
    lab = labels[ii, jj]
    sizes = np.bincount(lab)
    t_sum = np.bincount(lab, weights=stats.t[ii, jj])
    keep = (sizes[lab] >= cfg.min_cluster_points) & (t_sum[lab] / sizes[lab] > cfg.gamma + 2.0 * cfg.min_cluster_llr)
    if cfg.min_cluster_t_sum > 0:
        # the evidence of a cluster is the sum of its patches' statistics (2·log Λ each): a small
        # obstacle gives a few moderate T where no single one passes a strict γ
        keep &= t_sum[lab] >= cfg.min_cluster_t_sum
    return (ii[keep], jj[keep], lab[keep]) if keep.any() else None


def _group_columns(ii, jj, lab, stats: PatchStats, grid: Grid, cfg: FphtConfig, shape: tuple[int, int]) -> dict:
    """One stixel per (cluster, stixel-width column band): its box from the points' cells, the
    median obstacle disparity and the mean llr of its points."""
    h, w = shape
    vc, uc = grid.v_c[ii], grid.u_c[jj]
    band = np.floor(uc / cfg.stixel_width_px).astype(np.int64)
    key = lab.astype(np.int64) * (w // cfg.stixel_width_px + 2) + band
    groups, inv = np.unique(key, return_inverse=True)
    n = len(groups)
    # a point's cell: stride-sized, lifted by cell_lift strides (the obstacle part of a patch that
    # straddles an obstacle's foot is its upper part; the road is below)
    half_v, lift = cfg.stride_v_px / 2.0, cfg.cell_lift * cfg.stride_v_px
    v_top, v_bot = np.full(n, np.inf), np.full(n, -np.inf)
    np.minimum.at(v_top, inv, vc - half_v - lift)
    np.maximum.at(v_bot, inv, vc + half_v - lift)
    u_lo, u_hi = np.full(n, np.inf), np.full(n, -np.inf)
    np.minimum.at(u_lo, inv, uc - cfg.stride_u_px / 2.0)
    np.maximum.at(u_hi, inv, uc + cfg.stride_u_px / 2.0)
    counts = np.bincount(inv, minlength=n)
    llr = np.bincount(inv, weights=stats.llr[ii, jj], minlength=n) / counts
    alpha = stats.alpha_o[ii, jj]
    order = np.lexsort((alpha, inv))
    starts = np.searchsorted(inv[order], np.arange(n))
    disp = alpha[order][starts + (counts - 1) // 2]  # per-group median (lower middle)
    u = (groups % (w // cfg.stixel_width_px + 2)) * cfg.stixel_width_px
    v_top_i = np.clip(np.floor(v_top), 0, h - 1).astype(np.int32)
    v_bot_i = np.maximum(np.clip(np.ceil(v_bot) - 1, 0, h - 1).astype(np.int32), v_top_i)
    width = np.minimum(cfg.stixel_width_px, w - u)
    if cfg.columns_from_points:  # only the columns the band's point cells cover
        u1 = np.minimum(u + width, np.ceil(u_hi)).astype(np.int64)
        u = np.maximum(u, np.floor(u_lo)).astype(np.int64)
        width = np.maximum(u1 - u, 1)
    return {"u": u, "width": width, "v_top": v_top_i, "v_bottom": v_bot_i, "disparity": disp, "n_points": counts,
            "llr": llr}


def _checked_against_sgm(g: dict, disparity: np.ndarray, camera: CameraModel, cfg: FphtConfig) -> dict:
    """Stixels fitted to the SGM surface they stand on; those on surfaces taller than an obstacle dropped."""
    if cfg.fit_to_sgm:
        u, width, v_top, v_bot, keep = fit_to_disparity(
            g["u"], g["width"], g["v_top"], g["v_bottom"], g["disparity"], disparity, cfg.fit_tol_px,
            cfg.fit_tol_rel, cfg.fit_min_share, cfg.fit_drop_share, cfg.compiled)
        g = {**g, "u": u, "width": width, "v_top": v_top, "v_bottom": v_bot}
        g = {k: v[keep] for k, v in g.items()}
    if cfg.drop_tall_surfaces:
        keep = ~on_tall_surface(g["u"], g["width"], g["v_bottom"], g["disparity"], disparity, camera,
                                cfg.max_obstacle_height_m, cfg.fit_tol_px, cfg.fit_tol_rel, cfg.tall_surface_reach_px,
                                cfg.compiled, cfg.tall_counts_nearer, cfg.tall_min_valid_share)
        g = {k: v[keep] for k, v in g.items()}
    return g


def stixels_from_points(points: np.ndarray, stats: PatchStats, grid: Grid, camera: CameraModel,
                        cfg: FphtConfig, shape: tuple[int, int],
                        disparity: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Cluster obstacle points and cut the clusters into stixel columns (processing resolution).

    A point stands for the stride-sized cell around its patch centre, so a stixel spans from
    its highest to its lowest point's cell; its disparity is the median obstacle disparity α_o
    of its points, its llr the mean of theirs.
    """
    kept = _kept_points(points, stats, cfg)
    if kept is None:
        return make_columns(0)
    g = _group_columns(*kept, stats, grid, cfg, shape)
    if cfg.min_stixel_t_sum > 0:  # each stixel must carry evidence of its own, not only its cluster's
        strong = -2.0 * g["llr"] * g["n_points"] >= cfg.min_stixel_t_sum
        g = {k: v[strong] for k, v in g.items()}
    if disparity is not None:
        g = _checked_against_sgm(g, disparity, camera, cfg)
    n = len(g["u"])
    rows = g["v_bottom"] - g["v_top"] + 1
    with np.errstate(over="ignore"):
        confidence = 1.0 / (1.0 + np.exp(np.clip(g["llr"], -50, 50)))  # paper eq. 4
    return make_columns(
        n, **g, distance_m=depth_m(g["disparity"], camera), height_m=metric_height_m(rows, g["disparity"], camera),
        confidence=confidence, p_fpht=confidence, channels=np.full(n, CHANNEL_FPHT),
    )


@dataclass
class GridTrace:
    """What one grid did with every patch (:func:`detect_grid` with ``trace``): for tracing where an
    instance is lost (services.fpht.trace). Rows and columns are the grid's processing pixels;
    input pixel = processing pixel / ``scale`` (+ ``v_offset`` for rows)."""

    where: str
    grid: Grid
    tested: np.ndarray  # (Gi, Gj) bool: both hypotheses tested
    candidates: np.ndarray  # (Gi, Gj) bool: obstacle points by the test alone (T over γ, the plane fits)
    points: np.ndarray  # (Gi, Gj) bool: the points kept after visibility, edge strip and reverse test
    columns: dict[str, np.ndarray]  # the grid's stixels (processing pixels, before the bands merge)
    v_offset: float = 0.0  # input row of processing row 0
    scale: float = 1.0  # processing pixels per input pixel


@dataclass
class Diagnostics:
    """Counts of one detection run (one grid, or both bands summed)."""

    patches: int = 0  # grid patches
    tested: int = 0  # patches both hypotheses were tested on (textured, inside the right image)
    on_tall: int = 0  # patches not tested: mostly on a surface taller than the spec (skip_tall_share)
    untestable: int = 0  # patches not tested or points left out: the right camera cannot see their road
    unmatched: int = 0  # patches not tested: SGM's left-right check fails on most of their pixels
    nearer: int = 0  # obstacle points left out: nearer than the band's disparity range (not its own)
    points: int = 0  # obstacle points
    stixels: int = 0
    chroma_tested: int = 0  # patches also tested on a chroma channel (services.fpht.chroma)
    grey_input: int = 0  # band runs that wanted chroma but got a grey image (the camera's right_grey)
    inconsistent: int = 0  # obstacle points left out by the reverse test (services.fpht.reverse)
    beside_edge: int = 0  # obstacle points left out: road beside an obstacle's left edge (services.fpht.evidence)
    tentative: int = 0  # tentative stixels (FphtConfig.tentative_min_cluster_t_sum), beside the firm ones

    def __add__(self, other: "Diagnostics") -> "Diagnostics":
        return Diagnostics(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))

    def as_dict(self) -> dict[str, int]:
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}


def tall_surfaces(disparity: np.ndarray, camera: CameraModel, cfg: FphtConfig, near_px: float = np.inf) -> np.ndarray:
    """(h, w) bool: pixels on a surface taller than the spec (visibility.tall_surface_mask; at
    ``near_px`` or more always), once per grid for the patch skip and the visibility test."""
    fy_over_fb = camera.fy / (camera.fx * camera.baseline_m)
    if cfg.compiled:
        return kernels.tall_surface_mask(np.ascontiguousarray(disparity, np.float32),
                                         cfg.max_obstacle_height_m * fy_over_fb, cfg.fit_tol_px, cfg.fit_tol_rel,
                                         near_px)
    return tall_surface_mask(disparity, fy_over_fb, cfg.max_obstacle_height_m, cfg.fit_tol_px, cfg.fit_tol_rel,
                             near_px)


def on_tall_patches(tall: np.ndarray, grid: Grid, cfg: FphtConfig) -> np.ndarray:
    """(Gi, Gj) bool: patches whose pixels lie mostly (> cfg.skip_tall_share) in ``tall``
    (:func:`tall_surfaces`). A car, a wall or a tree is none of the spec's obstacles, and neither is
    it free road: testing such a patch costs a third of the far band's time and can only give
    stixels the tall-surface test drops."""
    if cfg.skip_tall_share is None:
        return np.zeros(grid.shape, bool)
    return tall_share(tall, grid) > cfg.skip_tall_share


def detect_grid(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, camera: CameraModel,
                cfg: FphtConfig, max_disparity: float | None = None,
                chroma: list[tuple[np.ndarray, np.ndarray]] | None = None,
                where: Literal["far", "near", "grid"] = "grid",
                trace: list[GridTrace] | None = None) -> tuple[dict[str, np.ndarray], Diagnostics]:
    """FPHT stixels and counts on one grid: float32 grey images, disparity and camera of one size.

    ``trace``: a list this grid's :class:`GridTrace` is appended to (nothing is kept otherwise).

    ``chroma``: (left, right) chroma channel pairs of the same size, tested too (:func:`evaluate_patches`).
    ``where``: which grid this is, a band of services.fpht.bands or the one grid (``cfg.edge_strip_in``).

    ``max_disparity``: the end of a band's SGM range (services.fpht.bands). SGM there reports any
    nearer surface at about that value, so such pixels always occlude (at least as much as that
    disparity says), and obstacle points beyond it are left to the band that sees them."""
    grid = patch_grid(disparity.shape, camera, cfg)
    if len(grid.v_s) == 0 or len(grid.u_s) == 0:
        if trace is not None:
            none = np.zeros(grid.shape, bool)
            trace.append(GridTrace(where=where, grid=grid, tested=none, candidates=none, points=none,
                                   columns=make_columns(0)))
        return make_columns(0), Diagnostics()
    sums = _valid_sums(disparity, grid, cfg.compiled)
    near_px = np.inf if max_disparity is None else float(max_disparity)
    needs_tall = cfg.skip_tall_share is not None or (cfg.visibility and cfg.tall_occluders_only)
    tall = tall_surfaces(disparity, camera, cfg, near_px) if needs_tall else None
    skip = on_tall_patches(tall, grid, cfg)
    # what can be decided before the test is not tested: patches whose road the right camera
    # cannot see, and those where SGM's left-right check mostly fails (the right camera sees
    # something else there: occlusion beside a nearer surface, two bad fits and no decision)
    road_d = np.maximum(road_disparity(np.arange(disparity.shape[0]), camera), 0.0)
    hidden = np.zeros(grid.shape, bool)
    if cfg.visibility:
        occluder = tall if cfg.tall_occluders_only else None
        if cfg.compiled:
            share = kernels.hidden_share(
                np.ascontiguousarray(disparity, np.float32), road_d.astype(np.float32), grid.v_s.astype(np.int64),
                grid.u_s.astype(np.int64), grid.size, cfg.visibility_tol_px,
                np.ones(disparity.shape, bool) if occluder is None else occluder)
        else:
            share = hidden_share(disparity, road_d, grid, cfg.visibility_tol_px, occluder)
        hidden = ~skip & (share > cfg.max_hidden_share)
    unmatched = np.zeros(grid.shape, bool)
    if cfg.min_sgm_valid_share > 0:
        unmatched = ~skip & ~hidden & (sgm_valid_share(disparity, grid, sums=sums) < cfg.min_sgm_valid_share)
    grid, stats, chroma_tested, channels = evaluate_patches(left, right, disparity, camera, cfg, sums,
                                                            skip | hidden | unmatched, chroma)
    points = obstacle_points(stats, cfg)
    candidates = points.copy() if trace is not None else None
    tcfg = cfg.tentative_config(where)
    weak = obstacle_points(stats, tcfg) if tcfg is not None else np.zeros_like(points)
    screen = _Screen(grid, disparity, road_d, camera, where, channels, max_disparity)
    # the rules that judge each point alone run once over both tiers' points
    seen = screen.per_point(points | weak, stats, cfg)
    nearer, beside_edge = seen.nearer & points, seen.beside_edge & points
    untestable = hidden | (seen.hidden & points)
    tiers = [(seen.points & points, cfg)] + ([(seen.points & weak, tcfg)] if tcfg is not None else [])
    (points, firm_stats, inconsistent), *weak_tier = screen.reverse(tiers, stats)
    cols = stixels_from_points(points, firm_stats, grid, camera, cfg, disparity.shape, disparity)
    tentative = make_columns(0)
    if weak_tier:
        weak_points, weak_stats, _ = weak_tier[0]
        tentative = _tentative_stixels(weak_points, weak_stats, cols, screen, tcfg)
    if trace is not None:
        trace.append(GridTrace(where=where, grid=grid, tested=stats.valid.copy(), candidates=candidates,
                               points=points.copy(), columns=cols))
    diag = Diagnostics(patches=int(grid.shape[0] * grid.shape[1]), tested=int(stats.valid.sum()), on_tall=int(skip.sum()),
                       untestable=int(untestable.sum()), unmatched=int(unmatched.sum()), nearer=int(nearer.sum()),
                       points=int(points.sum()),
                       stixels=len(cols["u"]), chroma_tested=chroma_tested, inconsistent=int(inconsistent.sum()),
                       beside_edge=int(beside_edge.sum()), tentative=count(tentative))
    return concat(cols, tentative), diag


@dataclass
class _Seen:
    """Obstacle points after the rules that judge each point alone, and what each rule left out."""

    points: np.ndarray
    nearer: np.ndarray  # nearer than the band's disparity range
    hidden: np.ndarray  # hidden behind a nearer surface
    beside_edge: np.ndarray  # on road beside an obstacle's left edge


@dataclass
class _Screen:
    """The rules between the test and the clusters on one grid: points nearer than the band, hidden
    behind a nearer surface, on road beside an obstacle's left edge (:meth:`per_point`), failing the
    reverse test (:meth:`reverse`). Both tiers go through them: the per-point rules once over the
    union of their points, the reverse statistic once over the union of their kept points."""

    grid: Grid
    disparity: np.ndarray
    road_d: np.ndarray
    camera: CameraModel
    where: str
    channels: list
    max_disparity: float | None

    def per_point(self, points: np.ndarray, stats: PatchStats, cfg: FphtConfig) -> _Seen:
        """Each point judged alone (its answer does not depend on the other points or on γ)."""
        grid, disparity, road_d, camera, channels = self.grid, self.disparity, self.road_d, self.camera, self.channels
        points = points.copy()
        nearer = np.zeros(grid.shape, bool)
        if self.max_disparity is not None:
            nearer = points & (stats.alpha_o > float(self.max_disparity))
            points &= ~nearer
        hidden = np.zeros(grid.shape, bool)
        if cfg.visibility and cfg.nearer_occluders and points.any():
            # any surface nearer than a point's own obstacle plane occludes it (visibility.hidden_behind_nearer)
            pi, pj = np.nonzero(points)
            alpha = stats.alpha_o[pi, pj].astype(np.float32)
            if cfg.compiled:
                behind = kernels.hidden_behind_nearer(
                    np.ascontiguousarray(disparity, np.float32), road_d.astype(np.float32),
                    grid.v_s.astype(np.int64), grid.u_s.astype(np.int64), grid.size, cfg.visibility_tol_px,
                    pi.astype(np.int64), pj.astype(np.int64), alpha, cfg.nearer_margin_px, cfg.nearer_margin_rel)
            else:
                behind = hidden_behind_nearer(disparity, road_d, grid, pi, pj, alpha, cfg.visibility_tol_px,
                                              cfg.nearer_margin_px, cfg.nearer_margin_rel)
            hid = behind > cfg.max_hidden_share
            hidden[pi[hid], pj[hid]] = True
            points[pi[hid], pj[hid]] = False
        beside_edge = np.zeros(grid.shape, bool)
        if cfg.edge_strip_in(self.where) and channels and points.any():
            # road beside an obstacle's left edge passes on the edge's columns (services.fpht.evidence)
            pi, pj = np.nonzero(points)
            if cfg.edge_strip == "near":  # where the road is nearer than split_m (the near band's range)
                near = grid.v_c[pi] >= road_row(cfg.split_m, camera)
                pi, pj = pi[near], pj[near]
            col = evidence_column(channels[0], grid.v_s[pi], grid.u_s[pj], grid.size, stats.alpha_o[pi, pj],
                                  stats.alpha_f[pi, pj], camera)
            right_of_cell = col > grid.u_c[pj] + cfg.stride_u_px / 2.0
            beside_edge[pi[right_of_cell], pj[right_of_cell]] = True
            points &= ~beside_edge
        return _Seen(points, nearer, hidden, beside_edge)

    def reverse(self, tiers: list[tuple[np.ndarray, FphtConfig]], stats: PatchStats
                ) -> list[tuple[np.ndarray, PatchStats, np.ndarray]]:
        """Per (points, config) tier: its points without those failing the reverse test at its γ,
        the statistics its sums use (T, or min(T, T_r) with ``reverse_evidence``) and the points
        the test removed. Only the points of clusters the tier's rules keep are tested: losing points
        never lets a cluster pass that failed (its sums only shrink), so testing the others would
        change nothing. T_r is computed once per point, whichever tiers keep it."""
        kept = [_kept_points(p, stats, c) if c.reverse_test and p.any() else None for p, c in tiers]
        t_r = np.zeros(self.grid.shape, np.float32)
        wanted = np.zeros(self.grid.shape, bool)
        for k in kept:
            if k is not None:
                wanted[k[0], k[1]] = True
        if wanted.any():
            pi, pj = np.nonzero(wanted)
            # on the forward test's own blurred images and noise σ of every channel
            cfg = tiers[0][1]  # the tiers differ in γ and T sums only (FphtConfig.tentative_config)
            t_r[pi, pj] = reverse_statistic(self.channels, self.grid.v_s[pi], self.grid.u_s[pj], self.grid.size,
                                            stats.alpha_o[pi, pj], self.camera, model_sigma_px=cfg.model_sigma_px,
                                            min_texture_snr=cfg.min_texture_snr, compiled=cfg.compiled)
        out = []
        for (points, cfg), k in zip(tiers, kept):
            inconsistent = np.zeros(self.grid.shape, bool)
            tier_stats = stats
            if k is not None:
                pi, pj = k[0], k[1]
                bad = ~(t_r[pi, pj] > cfg.gamma)  # the forward test's threshold (obstacle_points)
                inconsistent[pi[bad], pj[bad]] = True
                points = points & ~inconsistent
                if cfg.reverse_evidence:
                    # a point's evidence is what both directions agree on: the smaller of T and T_r
                    t = stats.t.copy()
                    t[pi, pj] = np.minimum(t[pi, pj], t_r[pi, pj])
                    tier_stats = replace(stats, t=t)
            out.append((points, tier_stats, inconsistent))
        return out


def _tentative_stixels(points: np.ndarray, stats: PatchStats, firm: dict[str, np.ndarray], screen: _Screen,
                       tcfg: FphtConfig) -> dict[str, np.ndarray]:
    """The tentative tier's stixels (``tentative`` 1) from its screened points, where no firm stixel
    lies (:meth:`FphtConfig.tentative_config` gives its γ and T sums)."""
    d = screen.disparity
    cols = stixels_from_points(points, stats, screen.grid, screen.camera, tcfg, d.shape, d)
    if count(cols) and count(firm):
        cols = select(cols, ~(overlap_fraction(cols, firm) > 0).any(axis=1))
    cols["tentative"][:] = 1
    return cols


def detect(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, camera: CameraModel,
           cfg: FphtConfig | None = None) -> dict[str, np.ndarray]:
    """FPHT stixels of one stereo pair on one grid (the disparity's).

    Args:
        left, right: input images, (H, W, 3) RGB or (H, W) grey, uint8/uint16, any size (resized
            here to the disparity's size).
        disparity: (h, w) float px at processing resolution, 0 = invalid (SGM; initialisation only).
        camera: the rig at the disparity's resolution.
    Returns:
        stixel columns (services.common.stixels) at processing resolution: u, width, v_top,
        v_bottom (inclusive), disparity (px), distance_m, height_m, n_points, llr (mean
        log L_free − log L_obst, negative for obstacles), confidence = p_fpht = 1/(1 + exp(llr)),
        channels = CHANNEL_FPHT. :func:`services.fpht.bands.detect_bands` runs this per band.
    """
    cfg = cfg or FphtConfig()
    disparity = np.asarray(disparity, dtype=np.float32)
    if disparity.ndim != 2:
        raise ValueError(f"disparity must be (h, w), got shape {disparity.shape}")
    if disparity.shape != (camera.height, camera.width):
        raise ValueError(f"disparity {disparity.shape} does not match the camera "
                         f"{(camera.height, camera.width)}; pass the camera at processing resolution")
    gl, gr = prepare_images(left, right, disparity.shape)
    return detect_grid(gl, gr, disparity, camera, cfg, chroma=one_grid_chroma(left, right, disparity.shape, cfg))[0]


def one_grid_chroma(left: np.ndarray, right: np.ndarray, shape: tuple[int, int],
                    cfg: FphtConfig) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The chroma channel pairs a one-grid test adds (``cfg.chroma_in("grid")``, both images in colour),
    resized to the grid's (h, w) ``shape``; None otherwise."""
    if not cfg.chroma_in("grid") or left.ndim != 3 or right.ndim != 3:
        return None
    h, w = shape
    return chroma_pairs(*(resize_to(img, w, h) for img in (left, right)), axes=cfg.chroma_axes)
