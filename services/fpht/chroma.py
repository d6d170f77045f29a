"""Colour evidence for FPHT: the test run again on two chroma channels, the statistics added.

A piece of cargo can have the grey value of the road behind it and still differ in colour (a
teal crate on brown asphalt): on the grey images both hypotheses then fit equally well and T
stays near 0. With sensor noise independent per colour channel, the log-likelihood ratio of a
patch over several channels is the sum of the channels' ratios, so T = Σ_c T_c. The channels
are grey (luminance, the test as it was) and opponent-colour differences,

    C1 = (R − G)/√2 (red–green, "rg"),  C2 = (R + G − 2B)/√6 (blue–yellow, "by"),

which carry no luminance: on a grey road they are nearly flat, most of their patches fail the
texture test and cost almost nothing; where they are textured, it is colour the grey test
cannot see. Each channel has its own noise σ (estimated per frame) and its own best offsets α:
the sum is a generalised likelihood ratio with per-channel nuisance parameters, a little more
generous on noise than one shared α, which γ and the cluster rules absorb (chosen on held-out
frames, services/fpht/MODEL.md §11). Either axis can be left out (FphtConfig.chroma_axes), each
costing about as much as the other.
"""

from __future__ import annotations

import numpy as np

from services.fpht.hypotheses import PatchStats
from services.stereo.sgm import pair_scale

# the opponent axes by name: red–green C1 and blue–yellow C2 (FphtConfig.chroma_axes)
AXES = {
    "rg": np.array([1.0, -1.0, 0.0], np.float32) / np.float32(np.sqrt(2.0)),
    "by": np.array([1.0, 1.0, -2.0], np.float32) / np.float32(np.sqrt(6.0)),
}


def opponent_channels(rgb: np.ndarray, axes=("rg", "by")) -> list[np.ndarray]:
    """(H, W, 3) RGB (any numeric dtype) → one (H, W) float32 image in grey levels per axis."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"chroma needs an (H, W, 3) RGB image, got shape {rgb.shape}")
    x = np.asarray(rgb, np.float32)
    return [np.ascontiguousarray(x @ AXES[a]) for a in axes]


def chroma_pairs(left: np.ndarray, right: np.ndarray, axes=("rg", "by")) -> list[tuple[np.ndarray, np.ndarray]]:
    """(left, right) pairs of the chroma channels ``axes`` of an RGB image pair (8 or 16 bit;
    16-bit brought to 8-bit grey levels with the pair's common scale, as the grey images are)."""
    scale = pair_scale(left, right)
    if scale is not None:
        left, right = left * np.float32(scale), right * np.float32(scale)
    return list(zip(opponent_channels(left, axes), opponent_channels(right, axes)))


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
