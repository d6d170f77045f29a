from __future__ import annotations

import pytest
from pydantic import ValidationError

from services.stixels.config import StixelWorldConfig


def test_defaults_are_valid_and_in_the_issue_ranges():
    cfg = StixelWorldConfig()
    assert 5 <= cfg.stixel_width <= 8 and 2 <= cfg.row_step <= 4


@pytest.mark.parametrize("field, value", [("stixel_width", 0), ("outlier_probability", 1.0),
                                          ("disparity_sigma_px", 0.0), ("row_step", 17)])
def test_out_of_range_fields_are_named(field, value):
    with pytest.raises(ValidationError, match=field):
        StixelWorldConfig(**{field: value})


def test_sky_must_expect_more_invalid_cells_than_the_rest():
    with pytest.raises(ValidationError, match="p_invalid_sky"):
        StixelWorldConfig(p_invalid=0.5, p_invalid_sky=0.4)


def test_unknown_fields_are_refused():
    with pytest.raises(ValidationError, match="stixel_widht"):
        StixelWorldConfig(stixel_widht=8)
