"""Recording files without a bus: what is written, what the reader gives back, bad files refused."""

from __future__ import annotations

import base64
import json
import subprocess

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from proto.schema import encode
from services.record import channels as ch
from services.record.reader import RecordingError, frames_with_truth, open_recording, stereo_frames
from services.record.replay_command import due_s
from services.record.writer import Recorder, part_path
from tests.conftest import PYTHON, REPO
from tests.record import frames


def write(path, items, **kw) -> Recorder:
    with Recorder(path, "ego", **kw) as rec:
        for i, (name, key, payload) in enumerate(items):
            rec.add(name, key, payload, 1_000_000_000 + i * 50_000_000)
    return rec


@pytest.fixture
def recording(tmp_path):
    path = tmp_path / "r.mcap"
    items = frames.traffic(6)
    write(path, items)
    return path, items


def test_payloads_and_frame_order_come_back_unchanged(recording):
    path, items = recording
    with open_recording(path) as rec:
        assert rec.streams == ["camera.stereo", "camera.truth", "fusion.stixels"]
        got = [(msg.stream, msg.key, msg.payload) for msg in rec.messages()]
    assert got == items
    decoded = list(stereo_frames(path))
    assert [f.header.frame_id for f in decoded] == list(range(6))
    assert encode(decoded[2]) == items[6][2]
    joined = list(frames_with_truth(path))
    assert [(f.header.frame_id, t.header.frame_id) for f, t in joined] == [(i, i) for i in range(6)]
    assert np.array_equal(joined[2][1].instances, frames.truth(2).instances)


def test_truth_is_joined_by_frame_whatever_the_order(tmp_path):
    path = tmp_path / "mixed.mcap"
    items = []
    for fid in (0, 1, 2, 3):
        pair = [("camera.stereo", encode(frames.stereo(fid))), ("camera.truth", encode(frames.truth(fid)))]
        if fid % 2:
            pair.reverse()  # truth first
        items += [(name, frames.key(name), p) for name, p in pair if not (fid == 2 and name == "camera.truth")]
    items.append(("camera.truth", frames.key("camera.truth"), encode(frames.truth(9))))  # a frame not recorded
    write(path, items, foxglove=False)
    joined = [(f.header.frame_id, None if t is None else t.header.frame_id) for f, t in frames_with_truth(path)]
    assert joined == [(0, 0), (1, 1), (2, None), (3, 3)]
    with open_recording(path) as rec:
        assert "camera.truth" in rec.streams


def test_the_mcap_reader_lists_our_channels_and_the_foxglove_ones(recording):
    path, _ = recording
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == {frames.key("camera.stereo"), frames.key("camera.truth"), frames.key("fusion.stixels"),
                                 "/foxglove/camera/left", "/foxglove/fusion/stixels"}
        cam = by_topic[frames.key("camera.stereo")]
        assert cam.message_encoding == ch.MESSAGE_ENCODING
        assert cam.metadata["stream"] == "camera.stereo" and cam.metadata["message"] == "stereo_frame"
        assert summary.schemas[cam.schema_id].name == "lostcargo.stereo_frame"
        assert json.loads(summary.schemas[cam.schema_id].data)["schema_version"] == 1
        image_channel = by_topic["/foxglove/camera/left"]
        assert image_channel.message_encoding == "json"
        assert summary.schemas[image_channel.schema_id].name == "foxglove.CompressedImage"
        assert summary.schemas[image_channel.schema_id].encoding == "jsonschema"
        views = {}
        for _, channel, msg in reader.iter_messages(topics=["/foxglove/camera/left", "/foxglove/fusion/stixels"]):
            views.setdefault(channel.topic, json.loads(msg.data))
    image = views["/foxglove/camera/left"]
    assert image["format"] == "jpeg" and image["frame_id"]
    assert image["timestamp"] == {"sec": 1_700_000_000, "nsec": 0}
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(image["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (frames.H, frames.W, 3)
    boxes = views["/foxglove/fusion/stixels"]["points"]
    assert len(boxes) == 3
    assert boxes[1]["points"] == [{"x": 8.0, "y": 11.0}, {"x": 16.0, "y": 11.0}, {"x": 16.0, "y": 21.0},
                                  {"x": 8.0, "y": 21.0}]


def test_frames_arriving_out_of_order_are_put_in_frame_order(tmp_path):
    path = tmp_path / "shuffled.mcap"
    order = [1, 0, 3, 2, 5, 4]
    write(path, [("camera.stereo", frames.key("camera.stereo"), encode(frames.stereo(i))) for i in order],
          foxglove=False)
    assert [f.header.frame_id for f in stereo_frames(path, reorder_window=2)] == list(range(6))


def test_a_file_exists_under_its_name_only_once_finished(tmp_path):
    path = tmp_path / "live.mcap"
    rec = Recorder(path, "ego")
    name, key, payload = frames.traffic(1)[0]
    rec.add(name, key, payload, 1)
    assert part_path(path).exists() and not path.exists()
    rec.finish()
    assert path.exists() and not part_path(path).exists()
    other = Recorder(tmp_path / "given_up.mcap", "ego")
    other.abort()
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize("keep", [0.3, 0.9, 0.999])
def test_a_truncated_file_is_named_and_called_truncated(recording, tmp_path, keep):
    path, _ = recording
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(RecordingError, match=r"cut\.mcap: truncated"):
        open_recording(cut)
    with pytest.raises(RecordingError, match="truncated"):
        list(stereo_frames(cut))


def test_damaged_chunk_bytes_are_reported(recording, tmp_path):
    path, _ = recording
    data = bytearray(path.read_bytes())
    middle = len(data) // 3
    data[middle: middle + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"bad\.mcap: damaged"):
        with open_recording(bad) as rec:
            list(rec.messages())


def _foreign(path, topic="/chatter", encoding="json", metadata=None):
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("std_msgs/String", "jsonschema", b"{}")
        cid = w.register_channel(topic, encoding, sid, metadata or {})
        w.add_message(cid, 1, b"{}", 1)
        w.finish()


def test_foreign_files_are_refused_with_what_is_wrong(tmp_path):
    _foreign(tmp_path / "ros.mcap")
    with pytest.raises(RecordingError, match=r"ros\.mcap: holds no lostcargo channels.*/chatter \[json\]"):
        open_recording(tmp_path / "ros.mcap")
    (tmp_path / "text.mcap").write_text("not a recording at all")
    with pytest.raises(RecordingError, match=r"text\.mcap: not an MCAP file"):
        open_recording(tmp_path / "text.mcap")
    with pytest.raises(RecordingError, match="no such file"):
        open_recording(tmp_path / "absent.mcap")
    _foreign(tmp_path / "old.mcap", frames.key("camera.stereo"), ch.MESSAGE_ENCODING,
             {"stream": "camera.stereo", "schema_version": "0"})
    with pytest.raises(RecordingError, match="schema version 0"):
        open_recording(tmp_path / "old.mcap")


def test_replay_of_a_bad_file_exits_2_naming_it(tmp_path, recording):
    path, _ = recording
    cut = tmp_path / "half.mcap"
    cut.write_bytes(path.read_bytes()[:5000])
    done = subprocess.run([PYTHON, "-m", "services.cli", "replay", str(cut), "--no-progress"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert f"{cut}: truncated" in done.stderr


def test_stream_lists_are_checked():
    assert ch.parse_stream_list(None, ch.recordable(), ch.default_streams()) == ch.default_streams()
    assert "status" not in ch.default_streams() and "status" in ch.recordable()
    assert ch.parse_stream_list("camera.stereo, status", ch.recordable(), []) == ["camera.stereo", "status"]
    with pytest.raises(ValueError, match="liveliness"):
        ch.parse_stream_list("alive", ch.recordable(), [])
    with pytest.raises(ValueError, match="unknown stream 'camera'"):
        ch.parse_stream_list("camera", ch.recordable(), [])


def test_replay_pacing_follows_log_times_over_rate():
    assert [due_s(t, 10_000_000_000, 0.5) for t in (10_000_000_000, 10_100_000_000)] == [0.0, 0.2]
    with pytest.raises(ValueError, match="rate"):
        due_s(0, 0, -1.0)
