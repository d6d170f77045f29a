"""The column DP against brute force: with the f-dependent priors off the DP is exact, so the cost of
its segmentation must equal the best over every admissible segmentation of a short band."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from services.stixels.config import StixelWorldConfig
from services.stixels.dp import segment_columns
from tests.stixels.scenes import CAM

N = 6  # cells per band
RS, SW = 2, 8
CFG = StixelWorldConfig(stixel_width=SW, row_step=RS, gravity_cost=0.0, below_ground_cost=0.0, order_cost=0.0,
                        segment_cost=2.0, semantic_weight=0.7)
CAM_BAND = dataclasses.replace(CAM, width=SW, height=N * RS)


def mix(x: float, sigma: float) -> float:
    g = math.exp(-0.5 * (x / sigma) ** 2) / (math.sqrt(2 * math.pi) * sigma)
    p = CFG.outlier_probability
    return -math.log(p / CFG.max_disparity_px + (1 - p) * g)


def seg_cost(cls: int, kb: int, kt: int, cells, road, sem) -> float:
    """Cost of one segment of the model in services.stixels.kernel, written out directly."""
    vals = cells[kb: kt + 1]
    valid = vals > 0
    f = vals[valid].mean() if valid.any() else None
    total = CFG.segment_cost
    for k in range(kb, kt + 1):
        d = cells[k]
        p_inv = CFG.p_invalid_sky if cls == 2 else CFG.p_invalid
        if d <= 0:
            total += -math.log(p_inv)
            continue
        total += -math.log(1 - p_inv)
        if cls == 0:
            total += mix(d - road[k], math.hypot(CFG.disparity_sigma_px, CFG.road_sigma_rel * road[k]))
        elif cls == 1:
            total += mix(d - f, CFG.disparity_sigma_px)
        else:
            total += mix(d, CFG.disparity_sigma_px)
    if cls == 2:  # sky where a road is expected
        total += CFG.sky_below_horizon_cost * float((road[kb: kt + 1] > 0).sum())
    if sem is not None:
        s = sem[:, kb: kt + 1].sum(axis=1)
        total += {0: min(s[0], s[2]), 1: min(s[1], s[2]), 2: s[2]}[cls]
    return total


def admissible(labels: tuple[int, ...], bounds: list[tuple[int, int]], road) -> bool:
    for i, (c, (kb, kt)) in enumerate(zip(labels, bounds)):
        if c == 0 and (road[kb: kt + 1] <= 0).any():
            return False
        if c == 2 and i != len(labels) - 1:
            return False  # the sky reaches the top
        if i and c == 0 and labels[i - 1] == 0:
            return False
    return True


def brute_force(cells, road, sem) -> float:
    best = math.inf
    for cuts in itertools.product([0, 1], repeat=N - 1):
        starts = [0] + [k + 1 for k, c in enumerate(cuts) if c]
        bounds = [(s, e - 1) for s, e in zip(starts, starts[1:] + [N])]
        for labels in itertools.product([0, 1, 2], repeat=len(bounds)):
            if admissible(labels, bounds, road):
                best = min(best, sum(seg_cost(c, kb, kt, cells, road, sem) for c, (kb, kt) in zip(labels, bounds)))
    return best


def band_image(cells: np.ndarray) -> np.ndarray:
    """(N·RS, SW) disparity whose cell k (bottom-up) is the constant cells[k]."""
    return np.repeat(cells[::-1], RS)[:, None].repeat(SW, axis=1).astype(np.float32)


@pytest.mark.parametrize("seed", range(12))
def test_dp_reaches_the_brute_force_optimum(seed):
    rng = np.random.default_rng(seed)
    road = np.array([9.0, 8.0, 7.0, 6.0, 0.0, 0.0])  # per cell, bottom-up; no road in the top two
    kind = seed % 3
    if kind == 0:  # road, then a box, then invalid sky
        cells = np.array([9.1, 7.9, 8.4, 8.5, 0.0, 0.0])
    elif kind == 1:  # noise and holes
        cells = np.where(rng.random(N) < 0.2, 0.0, rng.uniform(0.2, 12, N))
    else:  # road with an outlier and a far object
        cells = np.array([9.0, 14.0, 7.1, 3.0, 3.1, 2.9])
    cells = np.round(cells + rng.normal(0, 0.2, N) * (cells > 0), 2).clip(0, None)
    sem = None
    probs = None
    if seed % 2:
        p = rng.dirichlet([1, 1, 1], size=N).T.astype(np.float32)  # (3, N) bottom-up
        probs = np.repeat(p[:, ::-1], RS, axis=1)[:, :, None].repeat(SW, axis=2)
        sem = -CFG.semantic_weight * np.log(np.clip(p, CFG.semantic_floor, 1.0))
    seg = segment_columns(band_image(cells), CAM_BAND, CFG, probs=probs, road=np.repeat(road[::-1], RS))
    got = sum(seg_cost(int(c), int(kb), int(kt), cells, road, sem)
              for c, kb, kt in zip(seg.cls, seg.k_bottom, seg.k_top))
    assert seg.k_bottom[0] == 0 and seg.k_top[-1] == N - 1
    assert np.all(seg.k_bottom[1:] == seg.k_top[:-1] + 1)
    # the DP prices an object from a table over f (0.25 px bins, interpolated): a few 0.01 nats
    assert got == pytest.approx(brute_force(cells, road, sem), abs=0.05)
