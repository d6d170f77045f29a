"""The band layout follows the camera model: the rows it names are those the geometry says."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from proto.messages import CameraModel
from services.common import bands
from services.common.bands import band_layout, road_depth_at_row
from services.common.geometry import horizon_row

LAF = CameraModel(2268.36, 2225.54, 1048.64, 519.28, 0.2221, 1.18, 0.05, 2048, 1024)


def test_docstring_examples():
    result = doctest.testmod(bands)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize("split_m", [15.0, 25.0, 40.0])
def test_split_row_separates_far_road_from_near_road(split_m):
    b = band_layout(LAF, split_m)
    rows = np.arange(LAF.height)
    z = road_depth_at_row(rows, LAF)
    below_horizon = rows > horizon_row(LAF)
    # every road row above the split is farther than split_m, every row from it on nearer
    assert np.all(z[below_horizon & (rows < b.split_row)] >= split_m)
    assert np.all(z[rows >= b.split_row] < split_m)


def test_far_band_spans_horizon_margin_to_split_pad():
    b = band_layout(LAF, 25.0, horizon_margin_px=32, pad_px=16)
    assert b.far.v0 == int(np.floor(horizon_row(LAF) - 32))
    assert b.far.v1 == b.split_row + 16
    assert b.far.scale == 1.0 and b.near.scale == 0.5


def test_near_band_holds_a_tall_obstacle_standing_just_inside_it():
    b = band_layout(LAF, 25.0, max_height_m=0.6)
    # a 0.6 m obstacle whose foot is on the split row reaches fy·h/Z rows up
    top = b.split_row - LAF.fy * 0.6 / 25.0
    assert b.near.v0 <= top < b.near.v0 + 1
    assert b.near.v1 == LAF.height


def test_owner_is_the_band_of_the_foot_row():
    b = band_layout(LAF)
    assert list(b.owner([b.split_row - 1, b.split_row, LAF.height - 1])) == [True, False, False]


def test_bands_scale_with_the_image():
    half = band_layout(LAF.scaled(1024))
    full = band_layout(LAF)
    assert abs(half.split_row * 2 - full.split_row) <= 2


def test_bad_layout_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="band scales"):
        band_layout(LAF, near_scale=0.0)
    with pytest.raises(ValueError, match="positive"):
        band_layout(LAF, split_m=-1.0)
