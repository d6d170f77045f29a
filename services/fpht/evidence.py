"""Where in its patch an obstacle point's evidence lies, and the strip of road beside an edge.

Left of an obstacle's left edge lies a strip of road the right camera cannot see (it sees the
obstacle there), and SGM fattens the obstacle's disparity over it. A patch in that strip which
reaches the edge passes the test on the edge's columns: its free-space partner is the obstacle,
its obstacle plane finds road beside it in the right image. Its point's stixel cell, the patch
centre, is then on the road, and the stixel fitted to SGM stays there: a false positive a few
pixels left of every near obstacle with a contrasting edge. The visibility test cannot see it
(the obstacle is no taller than the spec, and no nearer than the point's own plane).

Per column q of the patch the forward test's residuals say which columns the obstacle plane
explains better:

    ΔSSD_q = Σ_p e_f(p, q)² − e_o(p, q)²,

e_h the gain/offset-free residual of hypothesis h (the left patch against its right partner
scaled to the same energy, as the test's SSD 2‖L_c‖²(1 − ρ)). :func:`evidence_column` is the
ΔSSD-weighted mean of the columns with ΔSSD > 0. A point whose evidence lies right of its own
cell stands for that strip; the patch one stride to the right holds the same edge nearer its
centre and is a point of its own when the edge is an obstacle's.

Example: a road striped across the rows, a bright box from column 24 on at disparity 8 in front
of it (road disparity 2): road columns 18 … 23 are hidden from the right camera. A patch at
columns 8 … 23, all road, tested with the box's plane against the road's, has its evidence in the
hidden strip, right of its centre (15.5):
    >>> from services.fpht.reverse import Channel
    >>> from proto.messages import CameraModel
    >>> cam = CameraModel(fx=100.0, fy=100.0, u0=32.0, v0=-1000.0, baseline_m=0.2, height_m=100.0,
    ...                   pitch_rad=0.0, width=64, height=40)
    >>> rng = np.random.default_rng(0)
    >>> road = (np.sin(np.arange(40) * 1.3)[:, None] * 60 + 120 + rng.normal(0, 2, (40, 64))).astype(np.float32)
    >>> left = road.copy(); left[:, 24:] = 250.0
    >>> right = np.roll(road, -2, axis=1); right[:, 16:] = 250.0
    >>> evidence_column(Channel(left, right, 0, 1.0), np.array([10]), np.array([8]), 16,
    ...                 np.array([8.0]), np.array([2.0]), cam).round(1).tolist()
    [18.0]
"""

from __future__ import annotations

import numpy as np

from proto.messages import CameraModel
from services.common.geometry import road_disparity
from services.fpht.reverse import Channel, _windows


def _residual2(lc: np.ndarray, partner: np.ndarray) -> np.ndarray:
    """(n, P, P) squared gain/offset-free residual of zero-mean left patches ``lc`` against partners."""
    rc = partner - partner.mean(axis=(1, 2), keepdims=True)
    el = np.sqrt(np.einsum("npq,npq->n", lc, lc))
    er = np.sqrt(np.einsum("npq,npq->n", rc, rc))
    scale = np.where(er > 1e-6, el / np.maximum(er, 1e-6), 0.0)[:, None, None]
    return (lc - scale * rc) ** 2


def evidence_column(channel: Channel, v_s: np.ndarray, u_s: np.ndarray, size: int, alpha_o: np.ndarray,
                    alpha_f: np.ndarray, camera: CameraModel) -> np.ndarray:
    """(n,) float: the column (the channel's pixels) of each point's obstacle evidence, the patch
    centre where no column favours the obstacle plane.

    Args:
        channel: the blurred images the forward test used (services.fpht.reverse.Channel).
        v_s, u_s: (n,) the points' patch corners; size: the patch side P.
        alpha_o: (n,) obstacle-plane disparities; alpha_f: (n,) the free-space plane's disparity
            at the patch's centre row (it follows the road's slant across the rows).
        camera: the rig of these images.
    """
    n = len(v_s)
    if n == 0:
        return np.zeros(0)
    p = np.arange(size, dtype=np.float32)
    rows = np.asarray(v_s, np.float32)[:, None] + p[None, :] - channel.row0  # (n, P), rows of the prepared images
    cols = np.asarray(u_s, np.float32)[:, None] + p[None, :]
    slant = road_disparity(rows + channel.row0, camera) \
        - road_disparity(np.asarray(v_s, np.float32)[:, None] + (size - 1) / 2.0, camera)
    d_free = (np.asarray(alpha_f, np.float32)[:, None] + slant).astype(np.float32)  # (n, P), per row
    own = channel.left[channel.row0:][rows.astype(np.intp)[:, :, None], cols.astype(np.intp)[:, None, :]]
    lc = own - own.mean(axis=(1, 2), keepdims=True)
    r_o = _windows(channel.right, rows[:, :, None], cols[:, None, :] - np.asarray(alpha_o, np.float32)[:, None, None])
    r_f = _windows(channel.right, rows[:, :, None], cols[:, None, :] - d_free[:, :, None])
    gain = np.maximum((_residual2(lc, r_f) - _residual2(lc, r_o)).sum(axis=1), 0.0)  # (n, P): ΔSSD > 0 per column
    total = gain.sum(axis=1)
    mean_q = np.where(total > 0, (gain * p[None, :]).sum(axis=1) / np.maximum(total, 1e-12), (size - 1) / 2.0)
    return np.asarray(u_s, np.float64) + mean_q
