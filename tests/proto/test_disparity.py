"""The Disparity message with its far band at input resolution: round trip and schema checks."""

from __future__ import annotations

import numpy as np
import pytest

from proto import ProtoError
from proto import messages as m
from proto.schema import decode, encode

CAM = m.CameraModel(fx=100.0, fy=100.0, u0=32.0, v0=16.0, baseline_m=0.22, height_m=1.2, pitch_rad=0.05,
                    width=64, height=32)  # processing resolution of a 128 × 64 input


def _disp(far=None, row0=0, input_width=128) -> m.Disparity:
    return m.Disparity(header=m.Header(source="t", frame_id=3, stamp_ns=1), camera=CAM,
                       disparity=np.ones((32, 64), np.float32), input_width=input_width,
                       far_disparity=far, far_row0=row0)


def test_far_band_round_trips_bit_exact():
    far = np.random.default_rng(0).uniform(0, 30, (20, 128)).astype(np.float32)
    out = decode(encode(_disp(far, row0=10)), m.Disparity)
    assert out.far_row0 == 10 and out.far_disparity.dtype == np.float32
    np.testing.assert_array_equal(out.far_disparity, far)


def test_message_without_far_band_still_decodes():
    out = decode(encode(_disp()), m.Disparity)
    assert out.far_disparity is None and out.far_row0 == 0


@pytest.mark.parametrize("far, row0, why", [
    (np.zeros((20, 64), np.float32), 0, "wide"),  # processing width, not the input's
    (np.zeros((20, 128), np.float32), 50, "rows"),  # runs past the input's 64 rows
    (np.zeros((20, 128), np.float32), -1, "rows"),
])
def test_far_band_that_does_not_fit_the_input_is_refused(far, row0, why):
    with pytest.raises(ProtoError, match=why) as err:
        decode(encode(_disp(far, row0)), m.Disparity)
    assert err.value.kind == "shape"


def test_non_finite_far_band_is_refused():
    far = np.full((4, 128), np.nan, np.float32)
    with pytest.raises(ProtoError) as err:
        decode(encode(_disp(far)), m.Disparity)
    assert err.value.kind == "non_finite"
