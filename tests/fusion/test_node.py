"""The fusion node driven in-process with an injected session that records what it publishes."""

from proto import messages as m
from services.fusion.config import FusionConfig
from services.fusion.node import FusionNode
from tests.fusion.test_frame import CAM_IN, IN_H, IN_W, messages
from tests.common.recording import RecordingSession


def camera_frame(fid):
    """What the fusion hears of a camera frame: its camera.frame announcement (no pixels)."""
    return m.FrameInfo(header=m.Header("t", fid, 123), camera=CAM_IN)


STREAM = {"disparity": "stereo.disparity", "heatmap": "uon.heatmap", "uon": "uon.stixels", "fpht": "fpht.stixels"}


def test_every_camera_frame_yields_one_fused_frame_or_one_drop():
    session = RecordingSession()
    now = [100.0]
    node = FusionNode(session, config=FusionConfig(deadline_ms=50.0))
    node.clock = lambda: now[0]  # the join's deadlines run on this clock
    node.setup()
    for fid in (1, 2, 3):
        node.handle("camera.frame", camera_frame(fid))
    for part, msg in messages(1).items():
        node.handle(STREAM[part], msg)  # frame 1 complete: published at once
    assert [f.header.frame_id for f in session.of("fusion/stixels", m.StixelFrame)] == [1]
    for part, msg in messages(2).items():
        if part != "fpht":
            node.handle(STREAM[part], msg)  # frame 2 lacks FPHT; frame 3 has only its camera header
    now[0] += 0.049
    node.tick()
    assert [f.header.frame_id for f in session.of("fusion/stixels", m.StixelFrame)] == [1]  # not yet due
    now[0] += 0.002
    node.tick()
    fused = session.of("fusion/stixels", m.StixelFrame)
    dropped = session.of("dropped/fusion", m.FrameDropped)
    assert [f.header.frame_id for f in fused] == [1, 2]
    assert not fused[0].degraded and fused[1].degraded and fused[1].missing == ["fpht.stixels"]
    assert len(fused[1]) == 1 and fused[1].channels.tolist() == [m.CHANNEL_UON]
    assert [(d.header.frame_id, d.stage) for d in dropped] == [(3, "fusion")]
    assert "no detector output" in dropped[0].reason
    assert node.status_extra()["frames"] == {"complete": 1, "degraded": 1, "dropped": 1, "skipped_by_stereo": 0}


def test_a_frame_stereo_skipped_is_forgotten_at_once():
    session = RecordingSession()
    node = FusionNode(session, config=FusionConfig(deadline_ms=50.0, max_pending_frames=2))
    now = [100.0]
    node.clock = lambda: now[0]
    node.setup()
    node.handle("camera.frame", camera_frame(1))
    for fid in (2, 3, 4, 5):  # a fast camera: stereo skips these, and says so
        node.handle("camera.frame", camera_frame(fid))
        node.handle("dropped", m.FrameDropped(header=m.Header("t", fid, 123), stage="stereo", reason="skipped"))
    for part, msg in messages(1).items():
        node.handle(STREAM[part], msg)  # frame 1 was not pushed out by the four skipped ones
    (fused,) = session.of("fusion/stixels", m.StixelFrame)
    assert fused.header.frame_id == 1 and not fused.degraded
    now[0] += 1.0
    node.tick()
    assert session.of("dropped/fusion", m.FrameDropped) == []  # stereo's records account for 2-5
    assert node.status_extra()["frames"]["skipped_by_stereo"] == 4


def test_config_change_moves_the_deadline():
    node = FusionNode(RecordingSession(), config=FusionConfig())
    node.setup()
    update = m.ConfigUpdate("fusion", 1, FusionConfig(deadline_ms=10.0).model_dump())
    ack = node.apply_update(update)
    assert ack.accepted and node.join.deadline_s == 0.01
    bad = node.apply_update(m.ConfigUpdate("fusion", 2, {"p_thresh": 1.5}))
    assert not bad.accepted and "p_thresh" in bad.error and node.config.p_thresh == FusionConfig().p_thresh


def test_a_corridor_publishes_what_it_keeps_out_of_the_lane():
    import numpy as np

    session = RecordingSession()
    node = FusionNode(session, config=FusionConfig(corridor_free_min=0.5, p_thresh=0.0))
    node.setup()
    parts = messages(4)
    probs = parts["heatmap"].probs.copy()
    probs[:, 30:, 10:14] = np.reshape([0, 0, 255], (3, 1, 1)).astype(np.uint8)  # obstacle's foot on the verge
    parts["heatmap"] = m.HeatMap(header=parts["heatmap"].header, probs=probs, input_width=IN_W)
    for part, msg in parts.items():
        node.handle(STREAM[part], msg)
    (lane,) = session.of("fusion/stixels", m.StixelFrame)
    (off,) = session.of("fusion/off_corridor", m.StixelFrame)
    assert lane.u.tolist() == [120] and off.u.tolist() == [20]
    assert (off.header.frame_id, off.method) == (4, "off-corridor")
    # without a corridor nothing goes to the off-corridor stream
    plain = RecordingSession()
    node = FusionNode(plain, config=FusionConfig(p_thresh=0.0))
    node.setup()
    for part, msg in parts.items():
        node.handle(STREAM[part], msg)
    assert plain.of("fusion/off_corridor", m.StixelFrame) == []
    assert plain.of("fusion/stixels", m.StixelFrame)[0].u.tolist() == [20, 120]


def test_stixels_taken_from_fphts_tentative_tier_are_counted():
    """A tentative FPHT stixel where UON's p(obstacle) is high (the obstacle of the test frame, 0.9)
    is reported, and the node's status counts it; the one on the road is not."""
    session = RecordingSession()
    node = FusionNode(session, config=FusionConfig())
    node.setup()
    parts = messages(1)
    f = parts["fpht"]
    parts["fpht"] = m.StixelFrame.from_columns(f.header, "fpht", 8, {
        **{k: getattr(f, k) for k in ("u", "width", "v_top", "v_bottom", "llr", "n_points", "height_m", "channels")},
        "tentative": [1, 1]})
    del parts["uon"]
    node.handle("camera.frame", camera_frame(1))
    node.handle("uon.stixels", m.StixelFrame.empty(f.header, "uon", 8))
    for part, msg in parts.items():
        node.handle(STREAM[part], msg)
    (fused,) = session.of("fusion/stixels", m.StixelFrame)
    assert fused.u.tolist() == [20] and fused.tentative.tolist() == [1]
    assert node.status_extra()["stixels_from_tentative"] == 1
