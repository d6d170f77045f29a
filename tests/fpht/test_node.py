"""The fpht node driven in-process: joins stereo frames and disparities by frame id."""

import numpy as np

from proto import messages as m
from services.fpht.config import FphtConfig
from services.fpht.detector import detect
from services.fpht.node import PAIR_WAIT_S, FphtNode
from tests.fpht import scenes
from tests.stereo.test_node_and_command import RecordingSession


CFG = FphtConfig(gamma=16.0)  # sensitive enough to find the scene's box (the default γ is not)


def _pair(fid, name="box"):
    r = scenes.scene(name)
    disp, cam = scenes.sgm(name)
    frame = m.StereoFrame(header=m.Header("synth", fid, 5), camera=r.camera, left=r.left, right=r.right)
    dmsg = m.Disparity(header=m.Header("synth", fid, 5), camera=cam, disparity=disp, input_width=r.camera.width)
    return frame, dmsg


def test_stixels_are_published_in_input_pixels_for_the_matching_frame():
    session = RecordingSession()
    node = FphtNode(session, config=CFG)
    node.setup()
    frame, dmsg = _pair(3)
    node.handle("stereo.frame", frame)
    node.handle("stereo.disparity", dmsg)
    (out,) = session.of("fpht/stixels", m.StixelFrame)
    assert out.header.frame_id == 3 and out.producer == "fpht" and len(out) > 0
    direct = detect(frame.left, frame.right, dmsg.disparity, dmsg.camera, CFG)
    assert out.u.tolist() == direct["u"].tolist()  # 1024 in, 1024 processing: the same pixels
    assert (out.channels == m.CHANNEL_FPHT).all() and (out.confidence == out.p_fpht).all()


def test_pixels_are_scaled_back_when_processing_is_smaller():
    session = RecordingSession()
    node = FphtNode(session, config=FphtConfig())
    node.setup()
    frame, dmsg = _pair(4)
    # pretend the camera delivered twice the resolution: nearest-neighbour upsampled images
    big = m.StereoFrame(header=frame.header, camera=frame.camera.scaled(2048),
                        left=np.repeat(np.repeat(frame.left, 2, 0), 2, 1),
                        right=np.repeat(np.repeat(frame.right, 2, 0), 2, 1))
    node.handle("stereo.frame", big)
    node.handle("stereo.disparity", dmsg)
    (out,) = session.of("fpht/stixels", m.StixelFrame)
    direct = detect(frame.left, frame.right, dmsg.disparity, dmsg.camera, FphtConfig())
    assert out.stixel_width == 16 and len(out) == len(direct["u"])
    assert (out.u == 2 * direct["u"]).all() and np.allclose(out.disparity, 2 * direct["disparity"])


def test_a_part_without_its_partner_is_dropped_with_a_reason_after_the_wait():
    session = RecordingSession()
    node = FphtNode(session, config=FphtConfig())
    now = [100.0]
    node.clock = lambda: now[0]
    node.setup()
    frame, _ = _pair(9)
    _, late = _pair(2)
    node.handle("stereo.frame", frame)
    node.handle("stereo.disparity", late)  # frame 2 was never seen
    node.tick()
    assert session.of("dropped/fpht", m.FrameDropped) == []  # both still wait for their partner
    now[0] += PAIR_WAIT_S
    node.tick()
    drops = {d.header.frame_id: d for d in session.of("dropped/fpht", m.FrameDropped)}
    assert set(drops) == {2, 9} and all(d.stage == "fpht" for d in drops.values())
    assert "stereo frame" in drops[2].reason and "disparity never arrived" in drops[9].reason
    assert session.of("fpht/stixels", m.StixelFrame) == []


def test_a_disparity_that_overtakes_its_frame_waits_for_it():
    session = RecordingSession()
    node = FphtNode(session, config=FphtConfig())
    node.setup()
    frame, dmsg = _pair(5)
    node.handle("stereo.disparity", dmsg)
    assert session.of("fpht/stixels", m.StixelFrame) == []
    node.handle("stereo.frame", frame)
    assert [f.header.frame_id for f in session.of("fpht/stixels", m.StixelFrame)] == [5]


def test_empty_input_still_produces_an_empty_frame():
    session = RecordingSession()
    node = FphtNode(session, config=FphtConfig())
    node.setup()
    frame, dmsg = _pair(6, "flat")
    blank = np.full_like(frame.left, 80)
    node.handle("stereo.frame", m.StereoFrame(header=frame.header, camera=frame.camera, left=blank, right=blank))
    node.handle("stereo.disparity", dmsg)
    (out,) = session.of("fpht/stixels", m.StixelFrame)
    assert len(out) == 0 and out.header.frame_id == 6


def test_frames_tested_grey_although_chroma_is_on_are_counted_in_the_status():
    """One grid (no far band) tests chroma only with chroma="all"; a grey right image then counts."""
    from services.stereo.sgm import to_grey

    session = RecordingSession()
    node = FphtNode(session, config=FphtConfig(chroma="all"))
    node.setup()
    frame, dmsg = _pair(5)
    node.handle("stereo.frame", frame)
    node.handle("stereo.disparity", dmsg)
    assert node.status_extra()["grey_only_frames"] == 0  # colour pair: tested in colour
    frame, dmsg = _pair(6)
    grey = m.StereoFrame(header=frame.header, camera=frame.camera, left=frame.left, right=to_grey(frame.right))
    node.handle("stereo.frame", grey)
    node.handle("stereo.disparity", dmsg)
    assert len(session.of("fpht/stixels", m.StixelFrame)) == 2  # still published, tested grey
    assert node.status_extra()["grey_only_frames"] == 1
    node.config = FphtConfig(chroma="off")
    node.handle("stereo.frame", _renumbered(grey, 7))
    node.handle("stereo.disparity", _renumbered(dmsg, 7))
    assert node.status_extra()["grey_only_frames"] == 1  # grey by choice is not counted


def _renumbered(msg, fid):
    """The message again under another frame id."""
    import dataclasses

    return dataclasses.replace(msg, header=m.Header("synth", fid, 5))
