"""The UON channel on one frame: processing width, grids and pixel units."""

import numpy as np
import pytest

from services.uon.config import UonConfig
from services.uon.inference import load_checked, probs_at
from services.uon.pipeline import disparity_on_grid, run_uon
from tests.uon.block_scene import CAM, H, W, scene

@pytest.fixture(scope="module")
def model(oracle_model):
    return load_checked(oracle_model, ["CPUExecutionProvider"], (1, 1))


def test_run_uon_reports_input_pixels_at_any_processing_width(model):
    for width in (128, 256, 512):
        res = run_uon(model, scene(), CAM, UonConfig(input_width=width, stixel_width=8 * width // W, view="full"),
                      np.full((H, W), 5.0, np.float32))
        assert res.probs.shape == (3, width // 2, width)
        assert res.columns["u"].tolist() == [64, 72], width
        assert res.columns["v_top"].min() == 90
        assert res.columns["disparity"].tolist() == pytest.approx([5.0, 5.0], rel=1e-3)


def test_disparity_on_grid_scales_values_and_keeps_invalid():
    d = np.zeros((4, 8), np.float32)
    d[:, 4:] = 6.0
    out = disparity_on_grid(d, (8, 16))
    assert out.shape == (8, 16) and set(np.unique(out).tolist()) == {0.0, 12.0}
