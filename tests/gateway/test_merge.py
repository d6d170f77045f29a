"""JSON merge patch and the 422 details that name the field."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from services.fusion.config import FusionConfig
from services.gateway.configurator import merge_patch, validation_details


@pytest.mark.parametrize("target, patch, expected", [
    ({"a": 1}, {"a": 2}, {"a": 2}),
    ({"a": 1, "b": 2}, {"b": None}, {"a": 1}),
    ({"a": {"x": 1, "y": 2}}, {"a": {"y": None, "z": 3}}, {"a": {"x": 1, "z": 3}}),
    ({"a": [1, 2]}, {"a": [3]}, {"a": [3]}),
    ({"a": 1}, {}, {"a": 1}),
    ({"a": 1}, {"b": {"c": None}}, {"a": 1, "b": {}}),
])
def test_rfc7386_cases(target, patch, expected):
    assert merge_patch(target, patch) == expected


def test_the_bad_field_is_named():
    with pytest.raises(ValidationError) as info:
        FusionConfig.model_validate({"p_thresh": 1.5, "sigma_d_px": 1.0})
    (detail,) = validation_details(info.value)
    assert detail["loc"] == ["body", "p_thresh"] and detail["type"] == "less_than_equal"
