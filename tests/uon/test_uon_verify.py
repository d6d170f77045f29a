"""The geometric check of UON stixels (services/uon/verify.py) on rendered scenes with known answers:
a box the appearance network drew over an upright obstacle passes, the same box over paint or a
shadow on the road fails."""

import numpy as np
import pytest

from services.common.stixels import make_columns
from services.uon.config import UonConfig
from services.uon.verify import box_statistics, verified
from tests.fpht import scenes

pytestmark = pytest.mark.slow
CFG = UonConfig()


def _box_of(mask: np.ndarray) -> dict:
    """One stixel over the bounding box of ``mask``."""
    vs, us = np.nonzero(mask)
    return make_columns(1, u=[us.min()], width=[us.max() - us.min() + 1], v_top=[vs.min()], v_bottom=[vs.max()])


def _t(r, cols) -> float:
    return float(box_statistics(r.left, r.right, cols, r.camera, search_px=CFG.verify_search_px,
                                model_error_px=CFG.verify_model_error_px)[0])


def _object_box(r) -> dict:
    return _box_of(r.instances == r.objects[0]["instance_id"])


def _footprint_box(r, plain) -> dict:
    return _box_of(np.abs(r.left.astype(np.int16) - plain.left.astype(np.int16)).max(axis=2) > 6)


@pytest.mark.parametrize("name", ["box5", "box_near"])
def test_a_box_over_an_upright_obstacle_passes(name):
    """The 5 cm box at 20 m (8 px tall at the native 2048 px focal length) and a 20 cm box at 10 m."""
    r = scenes.scene_native(name)
    assert _t(r, _object_box(r)) > CFG.verify_min_t


@pytest.mark.parametrize("name", ["mark5", "shadow5"])
def test_the_same_box_over_paint_or_a_shadow_fails(name):
    r = scenes.scene_native(name)
    cols = _footprint_box(r, scenes.scene_native("flat"))
    assert cols["v_bottom"][0] - cols["v_top"][0] >= 4  # really as large as the box in the image
    assert _t(r, cols) <= CFG.verify_min_t


def test_verified_drops_the_paint_keeps_the_box_and_marks_llr():
    box, mark = scenes.scene_native("box5"), scenes.scene_native("mark5")
    cols_box = _object_box(box)
    kept, dropped = verified(cols_box, box.left, box.right, box.camera, min_t=CFG.verify_min_t,
                             search_px=CFG.verify_search_px, model_error_px=CFG.verify_model_error_px)
    assert (len(kept["u"]), dropped) == (1, 0)
    assert kept["llr"][0] < 0  # −T/2: negative for an obstacle, as FPHT's llr
    cols_mark = _footprint_box(mark, scenes.scene_native("flat"))
    kept, dropped = verified(cols_mark, mark.left, mark.right, mark.camera, min_t=CFG.verify_min_t,
                             search_px=CFG.verify_search_px, model_error_px=CFG.verify_model_error_px)
    assert (len(kept["u"]), dropped) == (0, 1)
    # no check asked for: the stixels come back as they were
    same, dropped = verified(cols_mark, mark.left, mark.right, mark.camera, min_t=None, search_px=2.0,
                             model_error_px=0.1)
    assert same is cols_mark and dropped == 0


def test_an_untextured_box_gives_no_evidence_and_is_dropped():
    r = scenes.scene_native("flat")
    flat = np.full_like(r.left, 128)
    cols = make_columns(1, u=[300], width=[8], v_top=[200], v_bottom=[207])
    assert box_statistics(flat, flat, cols, r.camera, search_px=2.0, model_error_px=0.1)[0] == 0.0
    kept, dropped = verified(cols, flat, flat, r.camera, min_t=5.0, search_px=2.0, model_error_px=0.1)
    assert (len(kept["u"]), dropped) == (0, 1)


def test_a_box_whose_samples_leave_the_right_image_is_kept_untested():
    r = scenes.scene_native("box5")
    cols = make_columns(1, u=[0], width=[8], v_top=[300], v_bottom=[307])  # the left edge: u − d < 0
    assert np.isnan(box_statistics(r.left, r.right, cols, r.camera, search_px=2.0, model_error_px=0.1)[0])
    kept, dropped = verified(cols, r.left, r.right, r.camera, min_t=5.0, search_px=2.0, model_error_px=0.1)
    assert (len(kept["u"]), dropped) == (1, 0) and kept["llr"][0] == 0.0  # finite on the wire


def test_an_image_of_another_size_is_refused_with_its_shape():
    r = scenes.scene_native("flat")
    cols = make_columns(1, u=[300], width=[8], v_top=[200], v_bottom=[207])
    with pytest.raises(ValueError, match="do not match the camera"):
        box_statistics(r.left[:-1], r.right[:-1], cols, r.camera, search_px=2.0, model_error_px=0.1)
