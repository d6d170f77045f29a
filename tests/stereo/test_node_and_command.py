"""The stereo node driven in-process (injected session) and the `lostcargo disparity` command."""

import json

import cv2
import numpy as np
import pytest

from proto import messages as m
from proto.schema import decode, encode
from services.cli import main as cli_main
from services.stereo.config import StereoConfig
from services.stereo.encoding import decode_laf
from services.stereo.node import StereoNode
from tests.fpht import scenes
from tests.common.recording import RecordingSession


def test_node_publishes_disparity_keyed_by_frame_id_at_processing_resolution():
    r = scenes.scene("flat")
    session = RecordingSession()
    node = StereoNode(session, config=StereoConfig(processing_width=512))
    node.setup()
    frame = m.StereoFrame(header=m.Header("synth", 41, 7), camera=r.camera, left=r.left, right=r.right)
    node.handle("camera.stereo", frame)
    (out,) = session.of("stereo/disparity", m.Disparity)
    assert out.header.frame_id == 41 and out.input_width == 1024
    assert out.disparity.shape == (256, 512) and out.camera.width == 512
    assert out.disparity.dtype == np.float32 and out.disparity.min() >= 0


def test_node_holds_the_newest_frame_while_the_fusion_has_max_in_flight_unfinished():
    r = scenes.scene("flat")
    session = RecordingSession()
    node = StereoNode(session, config=StereoConfig(processing_width=256, max_in_flight=1, in_flight_timeout_s=2.0))
    now = [100.0]
    node.clock = lambda: now[0]
    node.setup()

    sent = {}

    def camera(i):  # through the node's dispatch, as the bus delivers it
        sent[i] = encode(m.StereoFrame(header=m.Header("synth", i, i), camera=r.camera, left=r.left, right=r.right))
        node._dispatch("camera.stereo", sent[i], "k")

    def fused(i):
        node.handle("fusion.stixels", m.StixelFrame.from_columns(m.Header("synth", i, i), "fusion", 8, {}))

    def matched():
        return [d.header.frame_id for d in session.of("stereo/disparity", m.Disparity)]

    camera(1)
    camera(2)  # no fusion has answered yet: no gate
    assert matched() == [1, 2]
    fused(1)
    fused(2)
    camera(3)
    camera(4)  # frame 3 in flight: 4 waits
    camera(5)  # and 5 replaces it, which is given up with the reason
    assert matched() == [1, 2, 3]
    (drop,) = session.of("dropped/stereo", m.FrameDropped)
    assert drop.header.frame_id == 4 and "in flight downstream" in drop.reason
    node.handle("dropped", m.FrameDropped(header=m.Header("synth", 3, 3), stage="fusion", reason="nothing"))
    assert matched() == [1, 2, 3, 5]  # the fusion's drop finished frame 3: the held frame goes
    camera(6)
    now[0] += 2.5  # the fusion fell silent: frame 5 stops counting and the gate opens
    node.tick()
    camera(7)
    assert matched() == [1, 2, 3, 5, 6, 7]
    assert node.status_extra() == {"in_flight": 2, "held_back": 1, "unanswered": 1}
    # each frame it matched handed on to UON and FPHT first, the very bytes it received
    handed = [(k, p) for k, p in session.sent if k.endswith("stereo/frame")]
    assert [decode(p, m.StereoFrame).header.frame_id for _, p in handed] == [1, 2, 3, 5, 6, 7]
    assert all(p == sent[decode(p, m.StereoFrame).header.frame_id] for _, p in handed)


def test_node_without_a_gate_matches_every_frame():
    r = scenes.scene("flat")
    session = RecordingSession()
    node = StereoNode(session, config=StereoConfig(processing_width=256, max_in_flight=None))
    node.setup()
    for i in range(3):
        node.handle("camera.stereo", m.StereoFrame(header=m.Header("synth", i, i), camera=r.camera, left=r.left,
                                                   right=r.right))
    assert len(session.of("stereo/disparity", m.Disparity)) == 3


def test_node_rebuilds_its_matcher_on_config():
    node = StereoNode(RecordingSession(), config=StereoConfig())
    node.setup()
    old = node.step.matchers.near
    node.on_config(StereoConfig(num_disparities=96))
    assert node.step.matchers.near is not old and node.step.matchers.near.getNumDisparities() == 96


def test_disparity_command_writes_lost_and_found_encoding(tmp_path):
    r = scenes.scene("flat")
    left, right, cam, out = tmp_path / "l.png", tmp_path / "r.png", tmp_path / "cam.json", tmp_path / "d" / "disp.png"
    cv2.imwrite(str(left), cv2.cvtColor(r.left, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(right), cv2.cvtColor(r.right, cv2.COLOR_RGB2BGR))
    cam.write_text(json.dumps(r.camera.to_cityscapes()))
    rc = cli_main(["disparity", "--left", str(left), "--right", str(right), "--camera", str(cam), "--out", str(out),
                   "--set", "processing_width=512"])
    assert rc == 0
    raw = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (512, 1024)  # written at the input's resolution
    d = decode_laf(raw)
    road = (r.labels == 1) & (r.disparity > 0) & (d > 0)
    assert np.median(np.abs(d - r.disparity)[road]) < 0.7  # half-resolution SGM, values in input pixels


def test_disparity_command_names_a_bad_config_field(tmp_path):
    with pytest.raises(SystemExit, match="num_disparities"):
        cli_main(["disparity", "--left", "x", "--right", "y", "--camera", "z", "--out", str(tmp_path / "o.png"),
                  "--set", "num_disparities=50"])
