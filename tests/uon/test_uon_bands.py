"""UON at the camera's resolution: the banded heat map, calibration, the ego mask and `lostcargo heatmap`."""

from __future__ import annotations

import numpy as np
import pytest

from services.camera.config import EgoMask, ego_mask_array
from services.common.bands import band_layout
from services.common.ego import cells_from_mask
from services.common.geometry import LAF_CAMERA_2048
from services.uon.config import UonConfig
from services.uon.inference import UonModel, load_checked
from services.uon.labels import BACKGROUND, OBSTACLE
from services.uon.pipeline import banded_probs, calibrate, heatmap_probs, stixels_from_probs

CAM = LAF_CAMERA_2048.scaled(512)  # 512 x 256


class Recorder:
    """A stand-in network: records the input sizes it is run on, answers 'obstacle' everywhere."""

    input_width = None
    predict = UonModel.predict  # the full view's pre-processing, then run()

    def __init__(self):
        self.shapes = []

    def run(self, batch):
        self.shapes.append(batch.shape[2:])
        out = np.zeros((1, 3) + batch.shape[2:], np.float32)
        out[:, OBSTACLE] = 1.0
        return out


def test_bands_run_far_rows_at_native_and_near_rows_downsampled():
    cfg = UonConfig(view="bands")
    net = Recorder()
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    probs = banded_probs(net, img, CAM, cfg)
    b = band_layout(CAM, cfg.split_m, far_scale=cfg.far_scale, near_scale=cfg.near_scale)
    assert (b.far.rows, CAM.width) in net.shapes  # native resolution
    assert (round(b.near.rows * 0.5), CAM.width // 2) in net.shapes
    assert probs.shape == (3, CAM.height, CAM.width)
    # above the far band nothing was processed: background; every row the bands cover is the network's
    covered = np.zeros(CAM.height, bool)
    covered[b.far.v0:] = True
    assert (probs[BACKGROUND, ~covered] == 1.0).all()
    assert np.allclose(probs[OBSTACLE, covered], 1.0)
    assert np.allclose(probs.sum(axis=0), 1.0)


def test_bands_only_where_the_input_is_wider_than_input_width():
    """The bands view adds the camera's own resolution; an input no wider than input_width has
    nothing finer to show, so it gets the one full view (the near band would only lose detail)."""
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    for width, calls in ((CAM.width, 1), (CAM.width // 2, 2)):
        net = Recorder()
        probs = heatmap_probs(net, img, CAM, UonConfig(view="bands", input_width=width))
        assert len(net.shapes) == calls, width
        assert probs.shape[1:] == (CAM.height, CAM.width)


def test_bands_refuse_a_camera_of_another_size():
    with pytest.raises(ValueError, match="camera is for"):
        banded_probs(Recorder(), np.zeros((100, 200, 3), np.uint8), CAM, UonConfig(view="bands"))


def test_temperature_flattens_and_keeps_a_distribution():
    p = np.array([[0.9], [0.08], [0.02]], np.float32)[:, :, None]
    assert calibrate(p, 1.0) is p
    q = calibrate(p, 2.0)
    assert np.allclose(q.sum(axis=0), 1.0) and q[0, 0, 0] < 0.9 and q.argmax(axis=0) == 0


def _hood_probs(cam):
    """Obstacle on the bottom 10 % of the image (where a hood is), free space above it."""
    probs = np.zeros((3, cam.height, cam.width), np.float32)
    probs[0] = 1.0
    hood = int(cam.height * 0.9)
    probs[:, hood:] = 0.0
    probs[OBSTACLE, hood:] = 1.0
    return probs


def test_ego_mask_removes_hood_stixels():
    probs = _hood_probs(CAM)
    disp = np.full((CAM.height, CAM.width), 20.0, np.float32)
    cfg = UonConfig(input_width=CAM.width)
    cols, _ = stixels_from_probs(probs, CAM, cfg, disp)
    assert len(cols["u"]) > 0  # without a mask the hood is an obstacle
    hood = EgoMask(polygon=[(0, 0.88), (1, 0.88), (1, 1), (0, 1)])
    cells = cells_from_mask(ego_mask_array(hood, CAM.width, CAM.height))  # as the frame carries it
    cols, _ = stixels_from_probs(probs, CAM, cfg, disp, cells)
    assert len(cols["u"]) == 0


def test_ego_mask_image_must_match_the_camera(tmp_path):
    import cv2

    path = tmp_path / "hood.png"
    cv2.imwrite(str(path), np.zeros((10, 20), np.uint8))
    with pytest.raises(ValueError, match="20x10.*512x256"):
        ego_mask_array(EgoMask(image=str(path)), 512, 256)
    with pytest.raises(ValueError, match="exactly one"):
        EgoMask()
    assert ego_mask_array(EgoMask(polygon=[(0, 0.5), (1, 0.5), (1, 1), (0, 1)]), 20, 10)[5:].all()


def test_heatmap_command_writes_p_obstacle_on_the_input_grid(oracle_model, tmp_path):
    import cv2

    from services.cli import main

    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    img[150:, :] = 100
    img[200:210, 100:120] = (255, 0, 0)
    left = tmp_path / "left.png"
    cv2.imwrite(str(left), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    for view in ("full", "bands"):
        out = tmp_path / f"p_{view}.npy"
        assert main(["heatmap", "--left", str(left), "--out", str(out), "--model", str(oracle_model),
                     "--set", "input_width=256", "--set", f'view="{view}"']) == 0
        p = np.load(out)
        assert p.dtype == np.float32 and p.shape == (CAM.height, CAM.width) and np.isfinite(p).all()
        assert p[205, 110] > 0.9 and p[170, 300] < 0.1
        # the same numbers the service's heat-map function gives
        model = load_checked(oracle_model, ["CPUExecutionProvider"], (1, 1))
        ref = heatmap_probs(model, img, CAM, UonConfig(input_width=256, view=view))[OBSTACLE]
        if ref.shape != p.shape:
            ref = cv2.resize(ref, (CAM.width, CAM.height), interpolation=cv2.INTER_LINEAR)
        assert np.allclose(p, ref, atol=1e-5)
