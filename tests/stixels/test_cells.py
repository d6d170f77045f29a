"""Reduction of the image to DP cells: medians of valid pixels, bottom-up, ragged edges."""

from __future__ import annotations

import numpy as np
import pytest

from services.stixels.cells import cell_disparity, cell_probs, cell_rows, grid_shape


def test_medians_bottom_up_and_invalid_cells():
    d = np.zeros((6, 4), np.float32)
    d[4:6, :] = [[1, 2, 3, 4], [5, 6, 7, 8]]  # bottom cell: median of 1..8 = 4.5
    d[2:4, :2] = 9.0  # middle cell: half valid
    d[0, 0] = 3.0  # top cell: 1 of 8 valid
    med, cnt = cell_disparity(d, 4, 2, 0.3)
    assert med.tolist() == [[4.5, 9.0, 0.0]]
    assert cnt.tolist() == [[8, 4, 1]]


def test_median_ignores_non_finite_and_keeps_the_dominant_surface():
    d = np.full((2, 5), 10.0, np.float32)
    d[0, 0], d[1, 1], d[1, 2] = np.nan, np.inf, 2.0
    med, cnt = cell_disparity(d, 5, 2, 0.3)
    assert med.tolist() == [[10.0]] and cnt.tolist() == [[8]]


def test_ragged_last_band_and_spare_top_rows():
    d = np.arange(7 * 10, dtype=np.float32).reshape(7, 10) + 1
    med, _ = cell_disparity(d, 4, 3, 0.3)
    assert med.shape == grid_shape(7, 10, 4, 3) == (3, 2)
    # band 2 = columns 8, 9; cell 0 = rows 4..6
    assert med[2, 0] == np.median(d[4:7, 8:10])
    assert cell_rows(0, 7, 3) == (4, 6) and cell_rows(1, 7, 3) == (1, 3)  # row 0 unused


def test_probs_are_cell_means():
    p = np.zeros((3, 4, 6), np.float32)
    p[1, 2:, :3] = 1.0
    p[0] = 1.0 - p[1]
    means = cell_probs(p, 3, 2)
    assert means.shape == (3, 2, 2)
    assert means[1].tolist() == [[1.0, 0.0], [0.0, 0.0]]
    np.testing.assert_allclose(means.sum(axis=0), 1.0)


def test_shape_errors():
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        cell_disparity(np.zeros(5, np.float32), 2, 2, 0.3)
    with pytest.raises(ValueError, match="row_step"):
        cell_disparity(np.zeros((1, 5), np.float32), 2, 2, 0.3)
    with pytest.raises(ValueError, match=r"\(C, H, W\)"):
        cell_probs(np.zeros((4, 4), np.float32), 2, 2)
