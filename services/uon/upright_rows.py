"""The rows of a UON stixel that stand upright, from the disparity under it.

The network's obstacle blob is often taller than the obstacle: on a 25 px log lying at 10 m its
argmax ran 100 px up the road behind it, and a stixel under half on its obstacle is a false
positive and a miss at once (the paper's metric). Disparity tells the two apart where appearance
cannot: an upright surface keeps one disparity over its rows, the road's disparity falls by the
slant B/H per row upwards. Each stixel's rows are therefore split into one upright segment, which
is kept, and road on either side of it (the same road plane above and below), by least squares on
the stixel's row-mean disparities:

    cost(a, b) = Σ_{a ≤ r < b} (d_r − d̄_ab)² + Σ_{r < a or r ≥ b} (d_r − β·v_r − ρ)² + λ·(cuts)

with β the road's slant, d̄_ab and ρ fitted, and λ (``penalty_px2``) charged per side cut off, so
that a cut must explain more than the noise of one more fitted mean. Rows without disparity count
for neither. The stixel is only ever shortened, never extended, and never below ``min_rows``.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _row_means(d, v0, v1, u0, u1, x, ok):
    """Mean valid (finite, > 0) disparity of each row of one box into x; ok[r] 1 where it has one."""
    for r in range(v1 - v0):
        s, k = 0.0, 0
        for c in range(u0, u1):
            val = d[v0 + r, c]
            if np.isfinite(val) and val > 0:
                s += val
                k += 1
        ok[r] = 1.0 if k else 0.0
        x[r] = s / k if k else 0.0


@numba.njit(cache=True)
def _spread(n, s, ss):
    """Sum of squared deviations from the mean of n values with sum s and sum of squares ss."""
    return ss - s * s / n if n > 0 else 0.0


@numba.njit(cache=True)
def _upright(d, v0, v1, u0, u1, slant, min_rows, penalty):
    top = v0.copy()
    bottom = v1.copy()
    for i in range(v0.shape[0]):
        n = v1[i] - v0[i]
        if n <= min_rows:
            continue
        x = np.empty(n)
        ok = np.empty(n)
        _row_means(d, v0[i], v1[i], u0[i], u1[i], x, ok)
        # prefix sums of the upright model (x) and of the road model (y = x - slant * row)
        cn = np.zeros(n + 1)
        cx = np.zeros(n + 1)
        cxx = np.zeros(n + 1)
        cy = np.zeros(n + 1)
        cyy = np.zeros(n + 1)
        for r in range(n):
            y = x[r] - slant * (v0[i] + r)
            cn[r + 1] = cn[r] + ok[r]
            cx[r + 1] = cx[r] + ok[r] * x[r]
            cxx[r + 1] = cxx[r] + ok[r] * x[r] * x[r]
            cy[r + 1] = cy[r] + ok[r] * y
            cyy[r + 1] = cyy[r] + ok[r] * y * y
        if cn[n] < 2:
            continue
        best = _spread(cn[n], cx[n], cxx[n])
        best_a, best_b = 0, n
        for a in range(n):
            for b in range(a + min_rows, n + 1):
                if a == 0 and b == n:
                    continue
                m = cn[b] - cn[a]
                if m < 1:
                    continue
                cost = _spread(m, cx[b] - cx[a], cxx[b] - cxx[a])
                mo = cn[a] + cn[n] - cn[b]
                cost += _spread(mo, cy[a] + cy[n] - cy[b], cyy[a] + cyy[n] - cyy[b])
                cost += penalty * ((a > 0) + (b < n))
                if cost < best:
                    best, best_a, best_b = cost, a, b
        top[i] = v0[i] + best_a
        bottom[i] = v0[i] + best_b
    return top, bottom


def upright_rows(disparity: np.ndarray, v0: np.ndarray, v1: np.ndarray, u0: np.ndarray, u1: np.ndarray,
                 slant_px_per_row: float, min_rows: int, penalty_px2: float) -> tuple[np.ndarray, np.ndarray]:
    """(v0, v1) of each box cut to its upright rows (v1 exclusive, both within the box).

    Args:
        disparity: (H, W) px on the boxes' grid, 0 or non-finite = invalid.
        v0, v1, u0, u1: the boxes, rows v0 … v1 − 1 and columns u0 … u1 − 1.
        slant_px_per_row: the road's disparity change per row, B/H.
        min_rows: the shortest segment kept.
        penalty_px2: λ, px² per side cut off.

    Example: 20 rows of road (slant 0.5 px per row) above 10 rows of an upright surface at 20 px:
        >>> d = np.zeros((40, 8), np.float32)
        >>> d[:30] = (0.5 * np.arange(30) + 5.0)[:, None]; d[20:30] = 20.0
        >>> upright_rows(d, np.array([0]), np.array([30]), np.array([0]), np.array([8]), 0.5, 2, 4.0)
        (array([20]), array([30]))
        >>> d[:20] = 20.0  # all upright: nothing is cut
        >>> upright_rows(d, np.array([0]), np.array([30]), np.array([0]), np.array([8]), 0.5, 2, 4.0)
        (array([0]), array([30]))
    """
    if len(v0) == 0:
        return v0.copy(), v1.copy()
    as_int = [np.ascontiguousarray(a, np.int64) for a in (v0, v1, u0, u1)]
    return _upright(np.ascontiguousarray(disparity, np.float32), *as_int, float(slant_px_per_row),
                    max(1, int(min_rows)), float(penalty_px2))
