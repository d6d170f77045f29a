"""The own vehicle travels with each frame as a coarse cell grid; every consumer reads it there."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from proto import messages as m
from proto.errors import ProtoError
from proto.schema import decode, encode
from services.camera.config import EgoMask, ego_mask_array
from services.common.ego import cells_from_mask, mask_on_grid, on_ego
from services.common.stixels import make_columns
from services.fpht.config import FphtConfig
from services.fpht.step import fpht_step
from services.stereo.config import StereoConfig
from services.stereo.step import StereoStep
from tests.process_replay import replay

HOOD = EgoMask(polygon=[(0.0, 0.8), (1.0, 0.8), (1.0, 1.0), (0.0, 1.0)])


def test_cells_cover_every_own_vehicle_pixel_and_come_back_on_any_grid():
    mask = ego_mask_array(HOOD, 100, 40)
    cells = cells_from_mask(mask)
    assert cells.shape == m.ego_cells_shape(100, 40) == (5, 13)
    back = mask_on_grid(cells, 100, 40, (40, 100))
    assert back[mask].all()  # no own-vehicle pixel is lost (cells only ever grow the mask)
    assert not back[:24].any()  # rows well above the hood stay free
    assert mask_on_grid(cells, 100, 40, (20, 50)).shape == (20, 50)


def test_stixels_mostly_on_the_hood_are_on_ego():
    cells = cells_from_mask(ego_mask_array(HOOD, 100, 40))
    cols = make_columns(3, u=[0, 0, 0], width=[8, 8, 8], v_top=[34, 20, 28], v_bottom=[39, 26, 39])
    assert on_ego(cols, cells, 100, 40).tolist() == [True, False, True]


def test_a_frame_carries_its_ego_mask_and_refuses_one_of_another_size():
    frame = replay.recorded_frames()[0]
    h, w = frame.left.shape[:2]
    good = dataclasses.replace(frame, ego_mask=cells_from_mask(ego_mask_array(HOOD, w, h)))
    assert np.array_equal(decode(encode(good), m.StereoFrame).ego_mask, good.ego_mask)
    bad = dataclasses.replace(frame, ego_mask=np.zeros((3, 3), np.uint8))
    with pytest.raises(ProtoError, match="ego_mask"):
        decode(encode(bad), m.StereoFrame)


def test_fpht_reports_nothing_on_the_own_vehicle():
    frame = replay.recorded_frames()[0]
    h, w = frame.left.shape[:2]
    disp = StereoStep(StereoConfig())(frame)
    plain = fpht_step(frame, disp, FphtConfig())
    assert len(plain) > 0  # the recording has FPHT stixels to remove
    everything = dataclasses.replace(frame, ego_mask=np.ones(m.ego_cells_shape(w, h), np.uint8))
    assert len(fpht_step(everything, disp, FphtConfig())) == 0
