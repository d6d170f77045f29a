"""The uon node driven in-process with a session that records what it publishes."""

import numpy as np
import pytest

from proto import messages as m
from services.uon.config import UonConfig
from services.uon.node import UonNode
from tests.common.recording import RecordingSession
from tests.uon.block_scene import CAM, H, W, scene


def camera_frame(fid, img=None):
    img = scene() if img is None else img
    return m.StereoFrame(header=m.Header("t", fid, 1), camera=CAM, left=img, right=img)


def disparity_frame(fid, value=6.0, width=W):
    cam = CAM.scaled(width)
    d = np.full((cam.height, cam.width), value, np.float32)
    return m.Disparity(header=m.Header("t", fid, 1), camera=cam, disparity=d.astype(np.float16), input_width=W)


class FakeClock:
    def __init__(self) -> None:
        self.now = 50.0

    def __call__(self) -> float:
        return self.now


def make_node(oracle_model, **over):
    # these frames show the left image to both cameras (a flat world): the geometric check of the
    # stixels is off unless a test asks for it
    cfg = dict(model_path=str(oracle_model), input_width=128, view="full", stixel_width=4, disparity_wait_ms=30,
               intra_op_threads=1, pace="camera", verify_min_t=None)
    n = UonNode(RecordingSession(), config=UonConfig(**{**cfg, **over}))
    n.clock = FakeClock()
    n.setup()
    return n


@pytest.fixture
def node(oracle_model):
    return make_node(oracle_model)


def test_stixels_that_fail_the_geometric_check_are_dropped_and_counted(oracle_model):
    """Both cameras see the same image: the red block lies at disparity 0, not standing on the road
    at its foot's disparity, so its two stixels fail the check."""
    n = make_node(oracle_model, verify_min_t=5.0)
    n.handle("camera.stereo", camera_frame(1))
    n.handle("stereo.disparity", disparity_frame(1))
    (st,) = n.session.of("uon/stixels", m.StixelFrame)
    assert len(st) == 0 and n.status_extra()["stixels_failed_check"] == 2


def test_stixels_without_any_valid_disparity_are_dropped_and_counted(oracle_model):
    """SGM found nothing under the red block (disparity 0 there, the road around it valid): its two
    stixels cannot be placed and are dropped; with require_disparity off they stay, at no distance."""
    d = disparity_frame(1)
    d.disparity[85:105, 60:84] = 0  # the block: input rows 90..99, columns 64..79 (the disparity is on the input grid)
    n = make_node(oracle_model)
    n.handle("camera.stereo", camera_frame(1))
    n.handle("stereo.disparity", d)
    (st,) = n.session.of("uon/stixels", m.StixelFrame)
    assert len(st) == 0 and n.status_extra()["stixels_without_disparity"] == 2
    n = make_node(oracle_model, require_disparity=False)
    n.handle("camera.stereo", camera_frame(1))
    n.handle("stereo.disparity", d)
    (st,) = n.session.of("uon/stixels", m.StixelFrame)
    assert len(st) == 2 and np.isinf(st.distance_m).all() and n.status_extra()["stixels_without_disparity"] == 0


def test_the_evaluations_in_process_path_drops_the_same_unplaced_stixels(oracle_model):
    """``run_uon`` (``services.uon.evaluate``, the quantisation check) applies the node's rules: the
    block whose box SGM left blank gives no stixel there either, and both of its stixels without the rule."""
    from services.uon.inference import load_checked
    from services.uon.pipeline import run_uon

    d = disparity_frame(1).disparity.astype(np.float32)
    d[85:105, 60:84] = 0
    cfg = make_node(oracle_model).config
    model = load_checked(str(oracle_model), cfg.providers, (1, 1), cfg.input_width)
    img = scene()
    assert len(run_uon(model, img, CAM, cfg, d, img).columns["u"]) == 0
    off = cfg.model_copy(update={"require_disparity": False})
    assert len(run_uon(model, img, CAM, off, d, img).columns["u"]) == 2


def test_heatmap_at_once_and_stixels_with_distance_when_disparity_comes(node):
    node.handle("camera.stereo", camera_frame(1))
    heat = node.session.of("uon/heatmap", m.HeatMap)
    assert len(heat) == 1 and heat[0].header.frame_id == 1
    assert heat[0].probs.shape == (3, 64, 128) and heat[0].probs.dtype == np.uint8 and heat[0].input_width == W
    assert heat[0].probs[1, 47, 35] > 250  # the red block, at processing width 128
    assert node.session.of("uon/stixels", m.StixelFrame) == []
    node.handle("stereo.disparity", disparity_frame(1, value=6.0, width=512))  # another grid: rescaled
    (st,) = node.session.of("uon/stixels", m.StixelFrame)
    assert not st.degraded and st.producer == "uon" and st.stixel_width == 8
    # in input pixels: columns 64..79 (two stixels of 8), rows 90..99
    assert st.u.tolist() == [64, 72] and st.width.tolist() == [8, 8]
    # rows 45..49 at processing size: the inclusive last row 49 covers input rows 98 and 99
    assert st.v_top.min() == 90 and st.v_bottom.max() == 99
    # disparity 6 px at 512 wide = 3 px in input pixels (256 wide)
    assert st.disparity.tolist() == pytest.approx([3.0, 3.0], rel=1e-3)
    assert st.distance_m[0] == pytest.approx(CAM.fx * CAM.baseline_m / 3.0, rel=1e-3)
    assert (st.channels == m.CHANNEL_UON).all() and (st.confidence > 0.9).all()


def test_disparity_first_pairs_at_once(node):
    node.handle("stereo.disparity", disparity_frame(5))
    node.handle("camera.stereo", camera_frame(5))
    (st,) = node.session.of("uon/stixels", m.StixelFrame)
    assert st.header.frame_id == 5 and not st.degraded and np.isfinite(st.distance_m).all()


def test_no_disparity_in_time_publishes_without_distance(node):
    node.handle("camera.stereo", camera_frame(2))
    node.tick()
    assert node.session.of("uon/stixels", m.StixelFrame) == []  # still waiting
    node.clock.now += 0.03
    node.tick()
    (st,) = node.session.of("uon/stixels", m.StixelFrame)
    assert st.degraded and st.missing == ["stereo.disparity"] and len(st) == 2
    assert np.isinf(st.distance_m).all()
    node.handle("stereo.disparity", disparity_frame(2))  # too late: nothing more for frame 2
    assert len(node.session.of("uon/stixels", m.StixelFrame)) == 1
    assert node.status_extra()["without_disparity"] == 1


def test_empty_road_gives_an_empty_stixel_frame(node):
    img = scene()
    img[90:100, 64:80] = 100
    node.handle("stereo.disparity", disparity_frame(3))
    node.handle("camera.stereo", camera_frame(3, img))
    (st,) = node.session.of("uon/stixels", m.StixelFrame)
    assert len(st) == 0 and st.header.frame_id == 3


def test_hot_swap_validates_first(node, random_model, tmp_path):
    old = node.step.model
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(b"\x00garbage")
    ack = node.apply_update(m.ConfigUpdate("uon", 1, {**node.config.model_dump(), "model_path": str(bad)}))
    assert not ack.accepted and "broken.onnx" in ack.error
    assert node.step.model is old and node.config.model_path != str(bad)
    ack = node.apply_update(m.ConfigUpdate("uon", 2, {**node.config.model_dump(), "model_path": str(random_model)}))
    assert ack.accepted, ack.error
    assert node.step.model is not old and node.step.model.path == random_model
    assert node.status_extra()["model_swaps"] == 1


def test_missing_model_fails_setup_naming_the_file(tmp_path):
    n = UonNode(RecordingSession(), config=UonConfig(model_path=str(tmp_path / "absent.onnx")))
    with pytest.raises(ValueError, match="absent.onnx"):
        n.setup()


@pytest.fixture
def paced(oracle_model):
    return make_node(oracle_model, pace="stereo")


def test_paced_on_stereo_uon_works_on_the_frames_stereo_matched(paced):
    assert [i.stream for i in paced.inputs] == ["stereo.frame", "stereo.disparity"]
    frame = camera_frame(3)
    frame.header.source = "image3"  # a Lost and Found source names each frame's image
    paced.handle("stereo.frame", frame)  # the heat map at once, while SGM runs
    assert [h.header.frame_id for h in paced.session.of("uon/heatmap", m.HeatMap)] == [3]
    disp = disparity_frame(3)
    disp.header.source = "image3"
    paced.handle("stereo.disparity", disp)
    (st,) = paced.session.of("uon/stixels", m.StixelFrame)
    assert st.header.frame_id == 3 and not st.degraded and len(st) > 0 and (st.distance_m > 0).all()
    assert paced.session.of("dropped/uon", m.FrameDropped) == []


def test_the_pace_is_chosen_at_start(paced, node):
    assert [i.stream for i in node.inputs] == ["camera.stereo", "stereo.disparity"]
    ack = paced.apply_update(m.ConfigUpdate("uon", 1, {**paced.config.model_dump(), "pace": "camera"}))
    assert not ack.accepted and "next start" in ack.error
    assert paced.config.pace == "stereo"


def test_paced_on_the_camera_the_newest_queued_frame_wins(node):
    from proto.schema import encode

    node._inbox.put("camera.stereo", encode(camera_frame(6)), "k")  # a newer frame is already queued
    node.handle("camera.stereo", camera_frame(5))
    assert node.session.of("uon/heatmap", m.HeatMap) == []
    (drop,) = node.session.of("dropped/uon", m.FrameDropped)
    assert drop.header.frame_id == 5 and "newer" in drop.reason
