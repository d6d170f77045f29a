"""AND / OR / probabilistic fusion of UON and FPHT stixels (paper §III-C, eqs. 1-7).

Everything here is a pure function on stixel columns (:mod:`services.common.stixels`) and arrays
on one common grid: the processing resolution of the disparity map. Stixel pixel fields, the heat
map ``probs`` (3, H, W) and ``disparity`` (H, W) all refer to that grid.

Correspondence: a UON and an FPHT stixel correspond when their intersection covers at least
``overlap_min`` of the smaller one (:func:`services.common.stixels.overlap_fraction`). On
duplicates the FPHT stixel is kept (the paper's rule) and marked with both channels; with
``duplicates = "both"`` the UON stixel is kept beside it and each is scored on its own.

Reading of the equations:

* **eq. 3** (UON): ``p(S_UON)`` is the mean of ``p(obstacle) + p(background)`` over the stixel's
  pixels; computed from the heat map for every OR stixel, also where UON reported none.
* **eq. 4** (FPHT): ``llr`` is the stixel's mean log likelihood ratio with the sign convention
  ``llr = log L(free) - log L(obstacle)`` (negative for obstacles), so ``1 / (1 + exp(llr))`` is
  high on obstacles. It is multiplied by the clustering prior
  ``σ((n - n₀)/s_n) · σ((h - h₀)/s_h)``; the paper's turning points are n₀ = 10 points and h₀ = 10 cm,
  ours n₀ = 0 (tuned on held-out frames, see :mod:`services.fusion.tune`).
  Stixels without an FPHT part get the neutral ``p_fpht_missing`` = 0.5. With
  ``fpht_prior_mode = "shrink"`` the prior instead pulls eq. 4 towards 0.5
  (``0.5 + (p - 0.5)·prior``): a weak cluster is then no evidence rather than evidence of free space.
* **eqs. 5-7** (disparity): ``i`` runs over the stixel's rows; ``d_i`` is the mean valid (> 0)
  disparity of row ``i`` across the stixel's width and ``h_S`` the number of such rows.
  ``e_o = Σ|d_i - d̄| / h_S`` (constant disparity: a fronto-parallel obstacle) and
  ``e_f = Σ|d_i - (d̄ + Δd·(r_i - r_ctr))| / h_S``: the paper prints ``Δd(r_ctr - r)`` without
  ``d̄``; we read the free-space model as the stixel's mean disparity plus the road slant around
  the centre row (disparity grows downwards, ``Δd = B/H`` px per row, scale-free). ``r_ctr`` is the
  mean of the rows with valid disparity, which is the centre row when all rows are valid and keeps
  the model centred on ``d̄`` otherwise. ``p(D) = 1 / (1 + exp((e_o - e_f) / σ_d))`` with
  σ_d = 1 px; 0.5 when fewer than ``min_valid_disparity_rows`` rows have disparity.
* **eqs. 1-2**: ``p(S) = N·Πp_k`` with ``N = p_UOpr / (p_UOpr·Πp_k + (1 - p_UOpr)·Π(1 - p_k))``,
  evaluated in log-odds form (identical, and stable), every cue clipped to
  ``[p_clip, 1 - p_clip]``. Beyond the paper each cue's log-odds may carry a weight
  (``weight_uon``, ``weight_fpht``, ``weight_disp``; 1 each is the paper): the cues are not
  equally reliable, nor independent, and a weight is the simplest calibration of both.

:func:`fuse_prob` keeps every OR candidate with its confidence; the caller applies ``p_thresh``
(so the evaluation can sweep it for Fig. 6).

Beyond the paper, FPHT's *tentative* stixels (weaker far-band evidence than FPHT's own rules,
``tentative`` 1) are not OR candidates: :func:`supported_tentative` adds those where UON's mean
p(obstacle) over the box reaches ``tentative_min_p_obstacle`` and no OR candidate corresponds, and
they are then scored like the rest (services/fpht/MODEL.md §15).
"""

from __future__ import annotations

import numpy as np

from proto.messages import CHANNEL_FPHT, CHANNEL_UON, CameraModel
from services.common.geometry import road_slant
from services.common.stixels import concat, count, make_columns, overlap_fraction, select
from services.fusion.config import FusionConfig


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.asarray(x, np.float64)))


def correspondence(uon: dict, fpht: dict, overlap_min: float) -> tuple[np.ndarray, np.ndarray]:
    """(UON stixels with an FPHT partner, FPHT stixels with a UON partner), two bool arrays."""
    nu, nf = count(uon), count(fpht)
    if nu == 0 or nf == 0:
        return np.zeros(nu, bool), np.zeros(nf, bool)
    ov = overlap_fraction(uon, fpht) >= overlap_min
    return ov.any(axis=1), ov.any(axis=0)


def _tagged(cols: dict, bits) -> dict:
    out = {k: v.copy() for k, v in cols.items()}
    out["channels"] = np.broadcast_to(np.asarray(bits, np.int32), (count(cols),)).copy()
    return out


def fuse_and(uon: dict, fpht: dict, cfg: FusionConfig = FusionConfig()) -> dict:
    """FPHT stixels that have a corresponding UON stixel (channels UON | FPHT), confidence 1."""
    _, f_hit = correspondence(uon, fpht, cfg.overlap_min)
    out = _tagged(select(fpht, f_hit), CHANNEL_UON | CHANNEL_FPHT)
    out["confidence"][:] = 1.0
    return out


def fuse_or(uon: dict, fpht: dict, cfg: FusionConfig = FusionConfig()) -> dict:
    """All FPHT stixels (with the UON bit where a UON stixel corresponds) then the UON stixels
    without an FPHT partner (every UON stixel with ``duplicates="both"``); confidence 1."""
    u_hit, f_hit = correspondence(uon, fpht, cfg.overlap_min)
    f_bits = np.where(f_hit, CHANNEL_UON | CHANNEL_FPHT, CHANNEL_FPHT)
    kept_uon = uon if cfg.duplicates == "both" else select(uon, ~u_hit)
    out = concat(_tagged(fpht, f_bits), _tagged(kept_uon, CHANNEL_UON))
    out["confidence"][:] = 1.0
    return out


# ---------------------------------------------------------------------------------------------
# per-stixel sums over rows, vectorised across stixels


def _rows_matrix(cols: dict, shape: tuple[int, int]):
    """Row indices (n, R) of every stixel (R = tallest stixel), a mask of the real ones, and the
    clipped half-open column range (u0, u1)."""
    h, w = shape
    v0 = np.clip(cols["v_top"].astype(np.int64), 0, h - 1)
    v1 = np.clip(cols["v_bottom"].astype(np.int64), 0, h - 1)
    u0 = np.clip(cols["u"].astype(np.int64), 0, w)
    u1 = np.clip(cols["u"].astype(np.int64) + cols["width"].astype(np.int64), 0, w)
    tallest = int((v1 - v0).max()) + 1 if len(v0) else 1
    rows = v0[:, None] + np.arange(tallest)[None, :]
    inside = (rows <= v1[:, None]) & (u1 > u0)[:, None]
    return np.minimum(rows, h - 1), inside, u0, u1


def _row_sums(image: np.ndarray, rows, u0, u1) -> np.ndarray:
    """Sum of ``image`` over columns [u0, u1) for each (stixel, row) pair, (n, R).

    Small stixel sets gather their pixels directly; large ones (many, tall and wide stixels) go
    through one cumulative sum over the rows they touch, whichever touches fewer pixels.
    """
    n, r = rows.shape
    widest = int((u1 - u0).max()) if n else 0
    lo, hi = int(rows.min()), int(rows.max()) + 1
    if n * r * widest <= (hi - lo) * image.shape[1]:
        cols = u0[:, None] + np.arange(widest)[None, :]
        inside = cols < u1[:, None]
        vals = image[rows[:, :, None], np.minimum(cols, image.shape[1] - 1)[:, None, :]]
        return np.where(inside[:, None, :], vals, 0).sum(axis=2, dtype=np.float64)
    cs = np.zeros((hi - lo, image.shape[1] + 1), np.float64)
    np.cumsum(image[lo:hi], axis=1, out=cs[:, 1:])
    return cs[rows - lo, u1[:, None]] - cs[rows - lo, u0[:, None]]


def _valid_row_sums(d: np.ndarray, rows, u0, u1) -> tuple[np.ndarray, np.ndarray]:
    """Per (stixel, row): sum and count of the valid (finite, > 0) disparities in [u0, u1)."""
    n, r = rows.shape
    widest = int((u1 - u0).max()) if n else 0
    lo, hi = int(rows.min()), int(rows.max()) + 1
    if n * r * widest <= (hi - lo) * d.shape[1]:
        cols = u0[:, None] + np.arange(widest)[None, :]
        vals = d[rows[:, :, None], np.minimum(cols, d.shape[1] - 1)[:, None, :]].astype(np.float64)
        ok = (cols < u1[:, None])[:, None, :] & np.isfinite(vals) & (vals > 0)
        return np.where(ok, vals, 0.0).sum(axis=2), ok.sum(axis=2).astype(np.float64)
    band = d[lo:hi].astype(np.float64)
    valid = np.isfinite(band) & (band > 0)
    return (_row_sums(np.where(valid, band, 0.0), rows - lo, u0, u1),
            _row_sums(valid.astype(np.float64), rows - lo, u0, u1))


def _check_grid(cols: dict, probs: np.ndarray | None, disparity: np.ndarray) -> None:
    if disparity.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got shape {disparity.shape}")
    if probs is not None and (probs.ndim != 3 or probs.shape[0] != 3 or probs.shape[1:] != disparity.shape):
        raise ValueError(f"probs must be (3, H, W) on the disparity grid {disparity.shape}, got {probs.shape}")
    bad = (cols["width"] <= 0) | (cols["v_bottom"] < cols["v_top"])
    if bad.any():
        raise ValueError(f"{int(bad.sum())} stixels have width <= 0 or v_bottom < v_top")


def p_uon(cols: dict, probs: np.ndarray, cue: str = "nonfree") -> np.ndarray:
    """Eq. 3: mean of p(obstacle) + p(background) over each stixel, (n,) float64; with
    ``cue="obstacle"`` the mean of p(obstacle) alone (a stixel on a car or a wall, which UON calls
    background, then counts against an obstacle instead of for it).

    Args:
        cols: stixel columns on the grid of ``probs``.
        probs: (3, H, W) float probabilities, or uint8 p · 255 (as on the bus), channels
            ``UON_CLASSES`` (free space, obstacle, background).
    """
    _check_grid(cols, probs, probs[0])
    if count(cols) == 0:
        return np.zeros(0)
    rows, inside, u0, u1 = _rows_matrix(cols, probs.shape[1:])
    nonfree = _row_sums(probs[1], rows, u0, u1)
    if cue == "nonfree":
        nonfree = nonfree + _row_sums(probs[2], rows, u0, u1)
    if probs.dtype == np.uint8:  # the bus's quantised heat map, p · 255
        nonfree *= 1.0 / 255.0
    s = np.where(inside, nonfree, 0.0).sum(axis=1)
    area = inside.sum(axis=1) * (u1 - u0)
    return np.where(area > 0, s / np.maximum(area, 1), 0.5)


def foot_free_share(cols: dict, probs: np.ndarray, rows_below: int) -> np.ndarray:
    """Mean p(free space) of the ``rows_below`` rows under each stixel's foot, same columns, (n,).

    Lost cargo lies on the road, so the road shows right under it; a stixel on a car, a wall or
    the verge stands on something else. Stixels whose foot is the image's last row get 1 (nothing
    below to contradict them).
    """
    _check_grid(cols, probs, probs[0])
    n = count(cols)
    if n == 0:
        return np.zeros(0)
    h = probs.shape[1]
    below = dict(cols)
    below["v_top"] = np.minimum(cols["v_bottom"].astype(np.int64) + 1, h - 1)
    below["v_bottom"] = np.minimum(cols["v_bottom"].astype(np.int64) + rows_below, h - 1)
    rows, inside, u0, u1 = _rows_matrix(below, probs.shape[1:])
    inside &= (cols["v_bottom"] < h - 1)[:, None]
    free = _row_sums(probs[0], rows, u0, u1)
    if probs.dtype == np.uint8:
        free *= 1.0 / 255.0
    area = inside.sum(axis=1) * (u1 - u0)
    return np.where(area > 0, np.where(inside, free, 0.0).sum(axis=1) / np.maximum(area, 1), 1.0)


def fpht_prior(n_points, height_m, cfg: FusionConfig = FusionConfig()) -> np.ndarray:
    """Clustering prior of an FPHT stixel: σ((n - n₀)/s_n) · σ((h - h₀)/s_h), each 0.5 at its turning point."""
    return (_sigmoid((np.asarray(n_points, np.float64) - cfg.prior_points_turn) / cfg.prior_points_scale)
            * _sigmoid((np.asarray(height_m, np.float64) - cfg.prior_height_turn_m) / cfg.prior_height_scale_m))


def p_fpht(cols: dict, cfg: FusionConfig = FusionConfig(), fpht_ran: bool = True) -> np.ndarray:
    """Eq. 4 times the prior for stixels with the FPHT channel bit; elsewhere ``p_fpht_missing``
    (FPHT tested there and found nothing), or neutral 0.5 when FPHT's stixels did not arrive."""
    if not fpht_ran:
        return np.full(count(cols), 0.5)
    llr = np.clip(cols["llr"].astype(np.float64), -50.0, 50.0)
    eq4 = 1.0 / (1.0 + np.exp(llr))
    prior = fpht_prior(cols["n_points"], cols["height_m"], cfg)
    p = eq4 * prior if cfg.fpht_prior_mode == "multiply" else 0.5 + (eq4 - 0.5) * prior
    return np.where((cols["channels"] & CHANNEL_FPHT) != 0, p, cfg.p_fpht_missing)


def disparity_energies(cols: dict, disparity: np.ndarray, slant_px_per_row: float,
                       min_rows: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. 5-6: (e_o, e_f, rows with disparity) per stixel; energies NaN where rows < ``min_rows``.

    Args:
        disparity: (H, W) px, 0 = invalid.
        slant_px_per_row: Δd, the road's disparity change per image row (B/H).
    """
    _check_grid(cols, None, disparity)
    n = count(cols)
    if n == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0, np.int64)
    rows, inside, u0, u1 = _rows_matrix(cols, disparity.shape)
    d = np.asarray(disparity)
    dsum, dcnt = _valid_row_sums(d, rows, u0, u1)
    ok = inside & (dcnt > 0.5)
    n_rows = ok.sum(axis=1)
    row_d = np.where(ok, dsum / np.maximum(dcnt, 1.0), 0.0)
    denom = np.maximum(n_rows, 1)
    d_mean = row_d.sum(axis=1) / denom
    r_ctr = np.where(ok, rows, 0).sum(axis=1) / denom
    e_o = np.where(ok, np.abs(row_d - d_mean[:, None]), 0.0).sum(axis=1) / denom
    free_model = d_mean[:, None] + slant_px_per_row * (rows - r_ctr[:, None])
    e_f = np.where(ok, np.abs(row_d - free_model), 0.0).sum(axis=1) / denom
    enough = n_rows >= min_rows
    return np.where(enough, e_o, np.nan), np.where(enough, e_f, np.nan), n_rows


def p_disp(cols: dict, disparity: np.ndarray, camera: CameraModel, cfg: FusionConfig = FusionConfig()) -> np.ndarray:
    """Eq. 7: 1 / (1 + exp((e_o - e_f) / σ_d)); 0.5 where the stixel has too little disparity."""
    e_o, e_f, _ = disparity_energies(cols, disparity, road_slant(camera), cfg.min_valid_disparity_rows)
    with np.errstate(invalid="ignore"):
        p = 1.0 / (1.0 + np.exp(np.clip((e_o - e_f) / cfg.sigma_d_px, -50.0, 50.0)))
    return np.where(np.isnan(p), 0.5, p)


def combine(cues: list[np.ndarray], p_prior: float, p_clip: float = 1e-4,
            weights: list[float] | None = None) -> np.ndarray:
    """Eqs. 1-2: Bayesian combination of independent cues under the prior ``p_prior``; with
    ``weights`` each cue's log-odds counts that many times (1 each: the paper's equations).

    Example: a cue of weight 0 says nothing, one of weight 2 counts twice:
        >>> [round(float(x), 3) for x in combine([np.array([0.8]), np.array([0.2])], 0.5, weights=[1.0, 0.0])]
        [0.8]
        >>> round(float(combine([np.array([0.8])], 0.5, weights=[2.0])[0]), 3)  # odds 4 -> 16
        0.941
    """
    weights = [1.0] * len(cues) if weights is None else list(weights)
    if len(weights) != len(cues):
        raise ValueError(f"{len(weights)} weights for {len(cues)} cues")
    logit = np.full(np.broadcast(*cues).shape if cues else (), np.log(p_prior / (1.0 - p_prior)))
    for p, w in zip(cues, weights):
        q = np.clip(np.asarray(p, np.float64), p_clip, 1.0 - p_clip)
        logit = logit + w * (np.log(q) - np.log1p(-q))
    return _sigmoid(logit)


def cue_weights(cfg: FusionConfig) -> list[float]:
    """The weights of the cues UON, FPHT and disparity in eqs. 1-2, in :func:`combine`'s order."""
    return [cfg.weight_uon, cfg.weight_fpht, cfg.weight_disp]


def fuse_prob(uon: dict, fpht: dict, probs: np.ndarray | None, disparity: np.ndarray | None,
              camera: CameraModel, cfg: FusionConfig = FusionConfig(), fpht_ran: bool = True) -> dict:
    """The OR candidates with ``p_uon``, ``p_fpht``, ``p_disp`` and the fused ``confidence``.

    No threshold is applied: ``above_threshold(out, cfg.p_thresh)`` is the reported set. A missing
    input (``probs`` or ``disparity`` None, or empty stixel columns for a channel that did not
    arrive) makes its cue neutral (0.5), so a degraded frame is fused from what is there.

    Args:
        uon, fpht: stixel columns on the disparity grid.
        probs: (3, H, W) float heat map on the disparity grid, channels free space, obstacle, background.
        disparity: (H, W) float px, 0 invalid.
        camera: the rig at the disparity's resolution.

    Example:
        >>> import numpy as np
        >>> from proto.messages import CameraModel
        >>> cam = CameraModel(100.0, 100.0, 50.0, 20.0, 0.2, 1.0, 0.0, 100, 40)
        >>> uon = make_columns(1, u=[10], width=[4], v_top=[20], v_bottom=[29])
        >>> probs = np.zeros((3, 40, 100), np.float32); probs[0] = 1.0; probs[:, 20:30, 10:14] = np.reshape([0.2, 0.7, 0.1], (3, 1, 1))
        >>> disp = np.zeros((40, 100), np.float32); disp[20:30, 10:14] = 8.0
        >>> out = fuse_prob(uon, make_columns(0), probs, disp, cam)  # the default cue: p(obstacle)
        >>> [round(float(out[k][0]), 3) for k in ("p_uon", "p_fpht", "p_disp", "confidence")]
        [0.7, 0.3, 0.622, 0.622]
        >>> out = fuse_prob(uon, make_columns(0), probs, disp, cam, FusionConfig(uon_cue="nonfree"))  # eq. 3
        >>> [round(float(out[k][0]), 3) for k in ("p_uon", "p_fpht", "p_disp", "confidence")]
        [0.8, 0.3, 0.622, 0.739]
    """
    return score_candidates(fuse_or(uon, fpht, cfg), probs, disparity, camera, cfg, fpht_ran=fpht_ran)


def score_candidates(cands: dict, probs: np.ndarray | None, disparity: np.ndarray | None,
                     camera: CameraModel | None, cfg: FusionConfig = FusionConfig(),
                     grid_cols: dict | None = None, fpht_ran: bool = True) -> dict:
    """Cues and fused confidence of given candidates (a copy of ``cands`` with the four fields set).

    ``grid_cols`` are the same candidates on the grid of ``probs`` / ``disparity`` when ``cands``
    themselves are in other pixels (the node keeps input-image geometry and scores on the grid).
    ``fpht_ran`` False: FPHT's stixels did not arrive for this frame, so its cue is neutral.
    """
    grid = cands if grid_cols is None else grid_cols
    if count(grid) != count(cands):
        raise ValueError(f"grid_cols has {count(grid)} stixels, cands {count(cands)}")
    if disparity is not None:
        _check_grid(grid, probs, disparity)
        if camera is None:
            raise ValueError("a camera at the disparity's resolution is needed for p(D)")
    elif probs is not None:
        _check_grid(grid, probs, probs[0])
    cands = {k: v.copy() for k, v in cands.items()}
    n = count(cands)
    if n == 0:
        return cands
    pu = p_uon(grid, probs, cfg.uon_cue) if probs is not None else np.full(n, 0.5)
    pf = p_fpht(cands, cfg, fpht_ran)
    pd = p_disp(grid, disparity, camera, cfg) if disparity is not None else np.full(n, 0.5)
    cands["p_uon"] = pu.astype(np.float32)
    cands["p_fpht"] = pf.astype(np.float32)
    cands["p_disp"] = pd.astype(np.float32)
    cands["confidence"] = combine([pu, pf, pd], cfg.p_prior, cfg.p_clip, cue_weights(cfg)).astype(np.float32)
    return cands


def supported_tentative(tentative: dict, grid_tentative: dict, others: dict, probs: np.ndarray | None,
                        cfg: FusionConfig = FusionConfig()) -> dict:
    """The tentative FPHT stixels UON supports, as candidates (channels UON | FPHT): mean p(obstacle)
    over the box at least ``cfg.tentative_min_p_obstacle`` and no stixel of ``others`` (the OR
    candidates, same pixels as ``tentative``) corresponding. ``grid_tentative``: the same stixels on the
    grid of ``probs``. None of them without a heat map or with the rule off."""
    if cfg.tentative_min_p_obstacle is None or probs is None or count(tentative) == 0:
        return make_columns(0)
    keep = p_uon(grid_tentative, probs, "obstacle") >= cfg.tentative_min_p_obstacle
    if count(others):
        keep &= ~(overlap_fraction(tentative, others) >= cfg.overlap_min).any(axis=1)
    return _tagged(select(tentative, keep), CHANNEL_UON | CHANNEL_FPHT)


def above_threshold(cols: dict, p_thresh: float) -> dict:
    """The stixels whose confidence reaches ``p_thresh``."""
    return select(cols, cols["confidence"] >= p_thresh)
