"""Road markings painted as hard negatives: in the road plane where the camera puts them, labels untouched."""

from __future__ import annotations

import numpy as np
import pytest

from services.common.bands import road_row
from services.uon.decals import KINDS, DecalOptions, paint_decals, paint_one
from services.uon.labels import BACKGROUND, FREE
from tests.uon.flat_road import CAM, road_frame


@pytest.mark.parametrize("distance_m,length_m,width_m", [(8.0, 3.0, 0.15), (25.0, 6.0, 0.2), (40.0, 3.0, 2.0)])
def test_a_dash_is_foreshortened_as_the_flat_road_predicts(distance_m, length_m, width_m):
    image, classes, _, depth = road_frame()
    before = image.copy()
    v, u = int(np.floor(road_row(distance_m, CAM))), 500
    z = float(depth[v, u])
    d = paint_one(np.random.default_rng(1), image, classes, depth, CAM, kind="dash", at=(v, u),
                  footprint=(length_m, width_m, 0.0))
    assert d is not None and d.kind == "dash"
    painted = np.abs(image - before).max(axis=2) > 0.5
    rows = np.nonzero(painted.any(axis=1))[0]
    # near end on row v, far end where the flat road is length_m farther (camera depth ≈ forward distance
    # for a camera pitched by 3°)
    assert abs(rows[-1] - v) <= 1
    assert abs(rows[0] - road_row(z + length_m, CAM)) <= 1.5, (rows[0], road_row(z + length_m, CAM))
    r = rows[-1] - 1  # a row wholly inside the dash: as wide as width_m at that row's distance
    cols = np.nonzero(painted[r])[0]
    assert abs(len(cols) - CAM.fx * width_m / depth[r, u]) <= 1.5, (len(cols), CAM.fx * width_m / depth[r, u])
    assert abs(cols.mean() - u) <= 2.0


def test_only_free_space_is_painted_and_no_label_changes():
    image, classes, _, depth = road_frame()
    classes[:, 600:700] = BACKGROUND  # a kerb strip through the road
    labels_before, image_before = classes.copy(), image.copy()
    rng = np.random.default_rng(7)
    decals = paint_decals(rng, image, classes, depth, CAM, DecalOptions(per_crop=30.0))
    assert {d.kind for d in decals} == set(KINDS)  # every kind drawn in 30 tries with this seed
    np.testing.assert_array_equal(classes, labels_before)
    changed = np.abs(image - image_before).max(axis=2) > 0.0
    assert changed.any()
    assert not (changed & (classes != FREE)).any()
    assert image.min() >= 0.0 and image.max() <= 255.0 + 1e-3


def test_nothing_is_painted_without_free_space_and_bad_input_is_refused():
    image, classes, _, depth = road_frame()
    classes[:] = BACKGROUND
    before = image.copy()
    assert paint_decals(np.random.default_rng(0), image, classes, depth, CAM, DecalOptions(per_crop=5.0)) == []
    np.testing.assert_array_equal(image, before)
    with pytest.raises(ValueError, match="float32"):
        paint_decals(np.random.default_rng(0), image.astype(np.uint8), classes, depth, CAM)
    with pytest.raises(ValueError, match="matching"):
        paint_decals(np.random.default_rng(0), image, classes[:-1], depth, CAM)
