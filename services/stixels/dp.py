"""The Stixel World (Pfeiffer & Franke, BMVC 2011) and Semantic Stixels (Schneider et al., IV 2016).

Public entry points:

* :func:`segment_columns` — the full ground / object / sky segmentation of every stixel band;
* :func:`stixel_world` — the *obstacle* stixels of our evaluation: object segments standing on the
  road surface, as stixel columns (:func:`services.common.stixels.make_columns`).

Pass ``probs`` (the UON heat map, (3, H, W) float, classes UON_CLASSES) to switch on the semantic
data term: each segment then also picks a semantic label among those its geometric class admits
(ground: free space or background; object: obstacle or background; sky: background) and pays
``−semantic_weight · Σ log p(label)`` over its cells, so disparity and semantics decide the cut
together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proto.messages import CHANNEL_STIXELS, CameraModel
from services.common.geometry import depth_m, metric_height_m
from services.common.stixels import make_columns
from services.stixels.cells import cell_disparity, cell_probs, cell_rows
from services.stixels.config import StixelWorldConfig
from services.stixels.kernel import GROUND, OBJECT, SKY, segment_bands
from services.stixels.road import estimate_road

CLASS_NAMES = {GROUND: "ground", OBJECT: "object", SKY: "sky"}
FREE_SPACE, OBSTACLE, BACKGROUND = 0, 1, 2  # UON_CLASSES order


@dataclass
class Segmentation:
    """Every segment of every band, bottom-up within a band, bands left to right.

    Per segment (arrays of equal length): ``band``; ``u``/``width`` (px); ``v_top``/``v_bottom``
    (image rows, bottom inclusive); ``k_bottom``/``k_top`` (cells); ``cls`` (0 ground, 1 object,
    2 sky); ``disparity`` (px: the object's fitted value, the mean measured one on ground, 0 on sky,
    −1 where a segment has no valid cell); ``semantic`` (UON class index, −1 without semantics);
    ``inliers`` (share of an object's valid cells within 2σ of its disparity); ``n_valid`` (valid
    pixels); ``p_nonfree`` (Semantic Stixels only, else None) the mean p(obstacle) + p(background)
    over the segment. ``road`` is the (H,) expected road disparity used, ``road_fitted`` whether it
    came from the data. ``shape`` is the disparity's (H, W).
    """

    band: np.ndarray
    u: np.ndarray
    width: np.ndarray
    v_top: np.ndarray
    v_bottom: np.ndarray
    k_bottom: np.ndarray
    k_top: np.ndarray
    cls: np.ndarray
    disparity: np.ndarray
    semantic: np.ndarray
    inliers: np.ndarray
    n_valid: np.ndarray
    road: np.ndarray
    road_fitted: bool
    shape: tuple[int, int]
    stixel_width: int
    row_step: int
    p_nonfree: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.band)

    def below(self) -> np.ndarray:
        """Index of the segment directly below each one in its band (−1 at the bottom)."""
        idx = np.arange(len(self)) - 1
        first = self.k_bottom == 0
        return np.where(first, -1, idx)

    def label_image(self) -> np.ndarray:
        """(H, W) int8 class per pixel (0 ground, 1 object, 2 sky; −1 in unused top rows)."""
        h, w = self.shape
        out = np.full((h, w), -1, np.int8)
        for i in range(len(self)):
            out[self.v_top[i]: self.v_bottom[i] + 1, self.u[i]: self.u[i] + self.width[i]] = self.cls[i]
        return out


def _check_inputs(disparity, camera: CameraModel, probs) -> tuple[np.ndarray, np.ndarray | None]:
    d = np.asarray(disparity)
    if d.ndim != 2:
        raise ValueError(f"disparity must be (H, W), got shape {d.shape}")
    if not np.issubdtype(d.dtype, np.floating):
        raise ValueError(f"disparity must be float pixels (0 = invalid), got {d.dtype}")
    h, w = d.shape
    if abs(camera.width - w) > 1:
        raise ValueError(f"camera width {camera.width} != disparity width {w}; pass camera.scaled({w})")
    d = np.where(np.isfinite(d), d, 0.0).astype(np.float32)
    if probs is None:
        return d, None
    p = np.asarray(probs)
    if p.shape != (3, h, w):
        raise ValueError(f"probs shape {p.shape} != (3, {h}, {w}) (classes UON_CLASSES on the disparity's grid)")
    if not np.issubdtype(p.dtype, np.floating):
        raise ValueError(f"probs must be float probabilities in [0, 1], got {p.dtype}")
    return d, p.astype(np.float32, copy=False)


def _params(cfg: StixelWorldConfig) -> tuple:
    return (cfg.disparity_sigma_px, cfg.road_sigma_rel, cfg.outlier_probability, cfg.max_disparity_px,
            cfg.p_invalid, cfg.p_invalid_sky, cfg.object_disparity_step_px, cfg.segment_cost,
            cfg.gravity_cost, cfg.below_ground_cost, cfg.gravity_tolerance_px, cfg.order_cost,
            cfg.order_tolerance_px, cfg.sky_below_horizon_cost)


def _road_of(d: np.ndarray, camera: CameraModel, cfg: StixelWorldConfig,
             road: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """(H,) road disparity per row, given or estimated, and whether it was fitted to ``d``."""
    fitted = road is None
    if road is None:
        road, fitted = estimate_road(d, camera, cfg)
    road = np.asarray(road, dtype=np.float64)
    if road.shape != (d.shape[0],):
        raise ValueError(f"road must be (H,) = ({d.shape[0]},), got shape {road.shape}")
    return road, fitted


def _cells(d: np.ndarray, p: np.ndarray | None, road: np.ndarray, cfg: StixelWorldConfig):
    """The DP's inputs per cell: disparities, valid counts, road disparities, class probabilities
    (None without ``p``) and semantic costs (zeros without)."""
    h = d.shape[0]
    sw, rs = cfg.stixel_width, cfg.row_step
    dcells, nvalid = cell_disparity(d, sw, rs, cfg.min_valid_fraction)
    dcells = np.minimum(dcells, np.float32(cfg.max_disparity_px))
    ncols, n = dcells.shape
    top, bottom = cell_rows(np.arange(n), h, rs)
    road_cells = np.interp(0.5 * (top + bottom), np.arange(h), road)
    road_cells = np.where(road[bottom] > 0, road_cells, 0.0)
    if p is None:
        return dcells, nvalid, road_cells, None, np.zeros((3, ncols, n), np.float32)
    cell_p = cell_probs(p, sw, rs)
    sem = -cfg.semantic_weight * np.log(np.clip(cell_p, cfg.semantic_floor, 1.0))
    return dcells, nvalid, road_cells, cell_p, sem


def _segment_sums(per_cell: np.ndarray, band: np.ndarray, k_bottom: np.ndarray, k_top: np.ndarray) -> np.ndarray:
    """Sums of a (bands, n) per-cell quantity over each segment's cells k_bottom..k_top."""
    c = np.zeros((per_cell.shape[0], per_cell.shape[1] + 1), np.float64 if per_cell.dtype.kind == "f" else np.int64)
    np.cumsum(per_cell, axis=1, out=c[:, 1:])
    return c[band, k_top + 1] - c[band, k_bottom]


def segment_columns(disparity: np.ndarray, camera: CameraModel, cfg: StixelWorldConfig | None = None,
                    probs: np.ndarray | None = None, road: np.ndarray | None = None) -> Segmentation:
    """Ground / object / sky segmentation of every stixel band.

    Args:
        disparity: (H, W) float disparity px, 0 or non-finite = invalid.
        camera: the rig at this resolution (``camera.width == W``).
        cfg: model settings (defaults: :class:`StixelWorldConfig`).
        probs: optional (3, H, W) float class probabilities (UON_CLASSES) → Semantic Stixels.
        road: optional (H,) expected road disparity per row (0 above the horizon); estimated from the
            disparity with :func:`services.stixels.road.estimate_road` when omitted.

    Returns:
        a :class:`Segmentation` (cells of ``cfg.row_step`` × ``cfg.stixel_width`` px).
    """
    cfg = cfg or StixelWorldConfig()
    d, p = _check_inputs(disparity, camera, probs)
    h, w = d.shape
    sw, rs = cfg.stixel_width, cfg.row_step
    if h < rs:
        raise ValueError(f"disparity has {h} rows, fewer than row_step {rs}")
    road, fitted = _road_of(d, camera, cfg, road)
    dcells, nvalid, road_cells, cell_p, sem = _cells(d, p, road, cfg)
    ncols, n = dcells.shape
    kb, kt, cl, ff, sl, inl, counts = segment_bands(
        dcells, road_cells, np.ascontiguousarray(sem, dtype=np.float64), cell_p is not None, _params(cfg))

    band = np.repeat(np.arange(ncols, dtype=np.int32), counts)
    take = np.arange(n)[None, :] < counts[:, None]
    k_bottom, k_top = kb[take], kt[take]
    v_top, _ = cell_rows(k_top, h, rs)
    _, v_bottom = cell_rows(k_bottom, h, rs)
    n_valid = _segment_sums(nvalid, band, k_bottom, k_top)
    p_nonfree = None
    if cell_p is not None:
        # every cell of a band has the same pixel count: the mean over cells is the mean over pixels
        nonfree = _segment_sums(cell_p[OBSTACLE] + cell_p[BACKGROUND], band, k_bottom, k_top)
        p_nonfree = (nonfree / (k_top - k_bottom + 1)).astype(np.float32)
    u = band * sw
    return Segmentation(
        band=band, u=u.astype(np.int32), width=np.minimum(sw, w - u).astype(np.int32),
        v_top=v_top.astype(np.int32), v_bottom=v_bottom.astype(np.int32),
        k_bottom=k_bottom.astype(np.int32), k_top=k_top.astype(np.int32), cls=cl[take].astype(np.int8),
        disparity=ff[take].astype(np.float32), semantic=sl[take].astype(np.int8),
        inliers=inl[take].astype(np.float32), n_valid=n_valid.astype(np.int32),
        road=road.astype(np.float32), road_fitted=bool(fitted), shape=(h, w), stixel_width=sw, row_step=rs,
        p_nonfree=p_nonfree,
    )


def obstacle_mask(seg: Segmentation, cfg: StixelWorldConfig | None = None) -> np.ndarray:
    """Which segments are obstacle stixels: objects standing on the road surface.

    An object stands on the road when the segment below it is ground (with Semantic Stixels: ground
    labelled free space) and its disparity is within ``foot_tolerance_px`` of the road's at its foot.
    """
    cfg = cfg or StixelWorldConfig()
    below = seg.below()
    has_below = below >= 0
    b = np.where(has_below, below, 0)
    on_ground = has_below & (seg.cls[b] == GROUND)
    if (seg.semantic >= 0).any():
        on_ground &= seg.semantic[b] == FREE_SPACE
        if cfg.semantic_obstacle_only:
            on_ground &= seg.semantic == OBSTACLE
    foot_row = np.clip(seg.v_bottom + 1, 0, seg.shape[0] - 1)  # the first ground row under the object
    foot = seg.road[foot_row]
    near = np.abs(seg.disparity - foot) <= cfg.foot_tolerance_px
    tall = (seg.k_top - seg.k_bottom + 1) >= cfg.min_object_cells
    return (seg.cls == OBJECT) & on_ground & near & tall & (seg.disparity > 0)


def obstacle_columns(seg: Segmentation, camera: CameraModel,
                     cfg: StixelWorldConfig | None = None) -> dict[str, np.ndarray]:
    """Stixel columns of the obstacle segments of ``seg`` (see :func:`obstacle_mask`)."""
    cfg = cfg or StixelWorldConfig()
    idx = np.nonzero(obstacle_mask(seg, cfg))[0]
    n = len(idx)
    if n == 0:
        return make_columns(0)
    disp = seg.disparity[idx].astype(np.float64)
    rows = seg.v_bottom[idx] - seg.v_top[idx] + 1
    extra = {}
    if seg.p_nonfree is not None:
        extra["p_uon"] = np.clip(seg.p_nonfree[idx], 0.0, 1.0)  # the paper's UON confidence (eq. 3)
    return make_columns(
        n, u=seg.u[idx], width=seg.width[idx], v_top=seg.v_top[idx], v_bottom=seg.v_bottom[idx],
        disparity=disp, distance_m=depth_m(disp, camera), height_m=metric_height_m(rows, disp, camera),
        confidence=seg.inliers[idx], n_points=seg.n_valid[idx], channels=np.full(n, CHANNEL_STIXELS), **extra,
    )


def stixel_world(disparity: np.ndarray, camera: CameraModel, cfg: StixelWorldConfig | None = None,
                 probs: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Obstacle stixels of the Stixel World (``probs`` None) or of Semantic Stixels (``probs`` given).

    Args:
        disparity: (H, W) float disparity px at processing resolution, 0 / non-finite = invalid.
        camera: the rig at this resolution (``camera.scaled(W)``).
        cfg: model settings.
        probs: optional (3, H, W) float32 heat map on the same grid, classes UON_CLASSES.

    Returns:
        stixel columns on the disparity's grid (``v_bottom`` inclusive), ordered by band then row:
        ``disparity`` the object's fitted disparity (px), ``distance_m``, ``height_m`` (box height at
        that distance), ``n_points`` valid pixels inside, ``confidence`` the share of its cells that
        agree with its disparity within 2σ, ``p_uon`` (Semantic Stixels) the mean
        p(obstacle) + p(background) inside, ``channels`` = CHANNEL_STIXELS.

    Example:
        >>> from services.common.geometry import road_disparity
        >>> cam = CameraModel(500.0, 500.0, 128.0, 64.0, 0.2, 1.2, 0.0, 256, 128)
        >>> d = np.repeat(np.maximum(road_disparity(np.arange(128.0), cam), 0)[:, None], 256, 1)
        >>> d[60:100, 100:140] = d[99, 0]  # a box standing on the road at row 99
        >>> cols = stixel_world(d.astype(np.float32), cam)
        >>> sorted(set(cols["u"].tolist())) == list(range(96, 144, 8))  # bands touching the box
        True
    """
    cfg = cfg or StixelWorldConfig()
    seg = segment_columns(disparity, camera, cfg, probs)
    return obstacle_columns(seg, camera, cfg)
