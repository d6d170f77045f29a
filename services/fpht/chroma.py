"""Colour evidence for FPHT: the test run again on two chroma channels, the statistics added.

A piece of cargo can have the grey value of the road behind it and still differ in colour (a
teal crate on brown asphalt): on the grey images both hypotheses then fit equally well and T
stays near 0. With sensor noise independent per colour channel, the log-likelihood ratio of a
patch over several channels is the sum of the channels' ratios, so T = Σ_c T_c. The channels
are grey (luminance, the test as it was) and two opponent-colour differences,

    C1 = (R − G)/√2,  C2 = (R + G − 2B)/√6,

which carry no luminance: on a grey road they are nearly flat, most of their patches fail the
texture test and cost almost nothing; where they are textured, it is colour the grey test
cannot see. Each channel has its own noise σ (estimated per frame) and its own best offsets α:
the sum is a generalised likelihood ratio with per-channel nuisance parameters, a little more
generous on noise than one shared α, which γ and the cluster rules absorb (chosen on held-out
frames, services/fpht/MODEL.md §11).
"""

from __future__ import annotations

import numpy as np

from services.fpht.hypotheses import PatchStats
from services.stereo.sgm import pair_scale

_C1 = np.array([1.0, -1.0, 0.0], np.float32) / np.float32(np.sqrt(2.0))
_C2 = np.array([1.0, 1.0, -2.0], np.float32) / np.float32(np.sqrt(6.0))


def opponent_channels(rgb: np.ndarray) -> list[np.ndarray]:
    """(H, W, 3) RGB (any numeric dtype) → [C1, C2], two (H, W) float32 images in grey levels."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"chroma needs an (H, W, 3) RGB image, got shape {rgb.shape}")
    x = np.asarray(rgb, np.float32)
    return [np.ascontiguousarray(x @ _C1), np.ascontiguousarray(x @ _C2)]


def chroma_pairs(left: np.ndarray, right: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(left, right) pairs of both chroma channels of an RGB image pair (8 or 16 bit; 16-bit
    brought to 8-bit grey levels with the pair's common scale, as the grey images are)."""
    scale = pair_scale(left, right)
    if scale is not None:
        left, right = left * np.float32(scale), right * np.float32(scale)
    return list(zip(opponent_channels(left), opponent_channels(right)))


def add_channel(a: PatchStats, b: PatchStats) -> PatchStats:
    """Statistics of channels a and b together: T summed over the channels a patch was tested in;
    its α, SSDs, energy and residual variance from the channel with the larger T (the one whose
    planes the point stands for, e.g. for the obstacle plane's fit and its disparity)."""
    ta, tb = np.where(a.valid, a.t, 0.0), np.where(b.valid, b.t, 0.0)
    from_b = b.valid & (~a.valid | (tb > ta))

    def pick(x, y):
        return np.where(from_b, y, x)

    return PatchStats(t=(ta + tb).astype(np.float32), ssd_f=pick(a.ssd_f, b.ssd_f), ssd_o=pick(a.ssd_o, b.ssd_o),
                      alpha_f=pick(a.alpha_f, b.alpha_f), alpha_o=pick(a.alpha_o, b.alpha_o),
                      energy=pick(a.energy, b.energy), valid=a.valid | b.valid, sigma=a.sigma,
                      sigma_r2=pick(a.sigma_r2, b.sigma_r2))
