"""UON stixels (Algorithm 1) on hand-made argmax images with known answers."""

import numpy as np
import pytest

from proto.messages import CHANNEL_UON, CameraModel, StixelFrame, Header
from services.common.geometry import depth_m
from services.uon.labels import BACKGROUND, FREE, OBSTACLE
from services.uon.stixels import aligned_obstacle, uon_stixels

CAM = CameraModel(fx=500.0, fy=500.0, u0=32.0, v0=20.0, baseline_m=0.2, height_m=1.2, pitch_rad=0.0,
                  width=64, height=48)


def road(h=48, w=64):
    a = np.full((h, w), BACKGROUND, dtype=np.uint8)
    a[h // 2:] = FREE
    return a


def as_list(cols):
    return list(zip(cols["u"].tolist(), cols["width"].tolist(), cols["v_top"].tolist(), cols["v_bottom"].tolist()))


class TestOneBlob:
    def test_box_and_disparity(self):
        a = road()
        a[30:36, 16:24] = OBSTACLE  # exactly one stixel column (width 8), rows 30..35
        disp = np.full(a.shape, 5.0, dtype=np.float32)
        disp[30:36, 16:24] = 10.0
        disp[31, 17] = 0.0  # an invalid pixel is left out of the mean
        cols = uon_stixels(a, disp, CAM, 8)
        assert as_list(cols) == [(16, 8, 30, 35)]
        assert cols["disparity"][0] == pytest.approx(10.0)
        assert cols["distance_m"][0] == pytest.approx(500 * 0.2 / 10.0)
        assert cols["height_m"][0] == pytest.approx(6 * (500 * 0.2 / 10.0) / 500)
        assert cols["n_points"][0] == 48
        assert cols["confidence"][0] == pytest.approx(1.0)
        assert cols["channels"][0] == CHANNEL_UON

    def test_blob_spanning_two_columns_gives_two_stixels(self):
        a = road()
        a[40:44, 12:28] = OBSTACLE  # columns 8..15 (half), 16..23 (full), 24..31 (half)
        cols = uon_stixels(a, None, None, 8)
        assert as_list(cols) == [(8, 8, 40, 43), (16, 8, 40, 43), (24, 8, 40, 43)]
        assert np.isinf(cols["distance_m"]).all() and (cols["disparity"] == 0).all()

    def test_minority_of_a_stixel_row_is_not_obstacle(self):
        a = road()
        a[40:44, 16:19] = OBSTACLE  # 3 of 8 pixels: the median is free space
        assert len(uon_stixels(a, None, None, 8)["u"]) == 0
        assert as_list(uon_stixels(a, None, None, 8, obstacle_fraction=0.25)) == [(16, 8, 40, 43)]

    def test_probs_give_confidence(self):
        a = road()
        a[30:32, 0:8] = OBSTACLE
        probs = np.zeros((3, *a.shape), dtype=np.float32)
        probs[FREE] = 1.0
        probs[:, 30:32, 0:8] = 0.0
        probs[OBSTACLE, 30:32, 0:8] = 0.6
        probs[BACKGROUND, 30:32, 0:8] = 0.3
        probs[FREE, 30:32, 0:8] = 0.1
        cols = uon_stixels(a, None, None, 8, probs)
        assert cols["confidence"][0] == pytest.approx(0.6)
        assert cols["p_uon"][0] == pytest.approx(0.9)
        assert len(uon_stixels(a, None, None, 8, probs, min_confidence=0.55)["u"]) == 1
        assert len(uon_stixels(a, None, None, 8, probs, min_confidence=0.65)["u"]) == 0


class TestTwoBlobsOneColumn:
    def test_label_change_splits_the_stixel(self):
        a = road()
        a[26:29, 40:48] = OBSTACLE
        a[33:40, 40:48] = OBSTACLE  # rows 29..32 free space in between
        disp = np.zeros(a.shape, dtype=np.float32)
        disp[26:29, 40:48] = 4.0
        disp[33:40, 40:48] = 8.0
        cols = uon_stixels(a, disp, CAM, 8)
        assert as_list(cols) == [(40, 8, 26, 28), (40, 8, 33, 39)]
        assert cols["disparity"].tolist() == pytest.approx([4.0, 8.0])
        assert cols["distance_m"].tolist() == pytest.approx(depth_m(np.array([4.0, 8.0]), CAM).tolist())

    def test_no_valid_disparity_means_unknown_distance(self):
        a = road()
        a[26:29, 40:48] = OBSTACLE
        cols = uon_stixels(a, np.zeros(a.shape, np.float32), CAM, 8)
        assert cols["disparity"][0] == 0 and np.isinf(cols["distance_m"][0]) and cols["height_m"][0] == 0

    def test_min_rows_drops_short_runs(self):
        a = road()
        a[26:27, 40:48] = OBSTACLE
        a[33:40, 40:48] = OBSTACLE
        assert as_list(uon_stixels(a, None, None, 8, min_rows=2)) == [(40, 8, 33, 39)]


class TestBorders:
    def test_obstacle_touching_bottom_and_right_border_with_partial_column(self):
        a = road(48, 62)  # 62 = 7 full columns of 8 + one of 6
        a[44:48, 56:62] = OBSTACLE
        cols = uon_stixels(a, None, None, 8)
        assert as_list(cols) == [(56, 6, 44, 47)]
        assert cols["confidence"][0] == pytest.approx(1.0)

    def test_obstacle_in_top_row_and_left_border(self):
        a = road()
        a[0:3, 0:8] = OBSTACLE
        assert as_list(uon_stixels(a, None, None, 8)) == [(0, 8, 0, 2)]

    def test_whole_column_obstacle(self):
        a = road()
        a[:, 8:16] = OBSTACLE
        assert as_list(uon_stixels(a, None, None, 8)) == [(8, 8, 0, 47)]


class TestContract:
    def test_empty_road_gives_no_stixels_and_valid_frame(self):
        cols = uon_stixels(road(), np.ones((48, 64), np.float32), CAM, 8)
        assert len(cols["u"]) == 0
        frame = StixelFrame.from_columns(Header("t", 1, 0), "uon", 8, cols)
        assert len(frame) == 0

    def test_columns_build_a_stixel_frame(self):
        a = road()
        a[30:36, 16:24] = OBSTACLE
        cols = uon_stixels(a, np.full(a.shape, 3.0, np.float32), CAM, 8)
        frame = StixelFrame.from_columns(Header("t", 1, 0), "uon", 8, cols)
        assert frame.rows()[0]["channels"] == ["uon"]

    def test_aligned_labels_count_columns(self):
        assert aligned_obstacle(np.zeros((4, 17), np.uint8), 8).shape == (4, 3)

    @pytest.mark.parametrize("bad, match", [
        (dict(argmax=np.zeros((4, 4), np.float32)), "integer"),
        (dict(disparity=np.zeros((3, 3))), "disparity shape"),
        (dict(stixel_width=0), "stixel_width"),
        (dict(probs=np.zeros((2, 48, 64))), "probs shape"),
    ])
    def test_bad_input_names_the_problem(self, bad, match):
        kw = dict(argmax=road(), disparity=None, camera=CAM, stixel_width=8)
        kw.update(bad)
        with pytest.raises(ValueError, match=match):
            uon_stixels(**kw)

    def test_camera_width_must_match_grid(self):
        with pytest.raises(ValueError, match="camera width"):
            uon_stixels(road(48, 128), np.zeros((48, 128)), CAM, 8)


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8])
def test_argmax3_is_numpys_argmax_ties_included(dtype):
    from services.uon.stixels import argmax3

    rng = np.random.default_rng(3)
    probs = rng.integers(0, 4, (3, 37, 53)).astype(dtype)  # few levels: many ties of two and three
    assert np.array_equal(argmax3(probs), probs.argmax(axis=0))
    assert argmax3(probs).dtype == np.uint8
    strided = np.asarray(rng.random((37, 53, 3)), dtype).transpose(2, 0, 1)  # the (H, W, 3) layout
    assert np.array_equal(argmax3(strided), strided.argmax(axis=0))
    with pytest.raises(ValueError, match="3, H, W"):
        argmax3(probs[:2])


class TestUprightRows:
    """The network's blob runs up the road behind a low obstacle; the disparity cuts it back to the
    obstacle's own rows (services/uon/upright_rows.py). Flat road of the 2048 px camera at 1024 px."""

    from services.common.geometry import LAF_CAMERA_2048 as _CAM2048
    CAM = _CAM2048.scaled(1024)

    def scene(self, distance_m: float, height_px: int, blob_above_px: int, noise_px: float = 0.0, seed: int = 0):
        """(argmax, disparity, foot row): a box ``height_px`` tall at ``distance_m`` on the flat road,
        columns 400..415, labelled obstacle ``blob_above_px`` rows higher than it is."""
        from services.common.geometry import disparity_px, horizon_row, road_disparity

        h, w = self.CAM.height, self.CAM.width
        rows = np.arange(h, dtype=np.float64)
        disp = np.where(rows > horizon_row(self.CAM) + 1, road_disparity(rows, self.CAM), 0.0)
        disp = np.repeat(disp[:, None], w, axis=1).astype(np.float32)
        d_box = float(disparity_px(distance_m, self.CAM))
        foot = int(np.argmin(np.abs(disp[:, 0] - d_box)))
        disp[foot - height_px + 1:foot + 1, 400:416] = d_box
        if noise_px:
            disp += np.random.default_rng(seed).normal(0.0, noise_px, disp.shape).astype(np.float32)
        argmax = np.where(rows[:, None] > horizon_row(self.CAM), FREE, BACKGROUND).astype(np.uint8).repeat(w, 1)
        argmax[foot - height_px - blob_above_px + 1:foot + 1, 400:416] = OBSTACLE
        return argmax, disp, foot

    @pytest.mark.parametrize("distance_m, height_px", [(10.0, 12), (20.0, 6), (40.0, 4)])
    def test_blob_running_up_the_road_is_cut_to_the_obstacle(self, distance_m, height_px):
        argmax, disp, foot = self.scene(distance_m, height_px, blob_above_px=3 * height_px, noise_px=0.1)
        as_labelled = uon_stixels(argmax, disp, self.CAM, 8)
        assert set(as_labelled["v_top"].tolist()) == {foot - 4 * height_px + 1}
        cut = uon_stixels(argmax, disp, self.CAM, 8, upright_penalty_px2=4.0)
        assert len(cut["u"]) == 2 and (cut["v_bottom"] == foot).all()
        assert np.abs(cut["v_top"] - (foot - height_px + 1)).max() <= 1
        assert cut["distance_m"] == pytest.approx([distance_m] * 2, rel=0.05)

    def test_an_obstacle_labelled_exactly_keeps_its_rows(self):
        argmax, disp, foot = self.scene(15.0, 30, blob_above_px=0, noise_px=0.3)
        cut = uon_stixels(argmax, disp, self.CAM, 8, upright_penalty_px2=4.0)
        assert (cut["v_top"] == foot - 29).all() and (cut["v_bottom"] == foot).all()

    def test_without_a_disparity_nothing_is_cut(self):
        argmax, _, foot = self.scene(10.0, 12, blob_above_px=36)
        cols = uon_stixels(argmax, None, None, 8, upright_penalty_px2=4.0)
        assert set(cols["v_top"].tolist()) == {foot - 47}
