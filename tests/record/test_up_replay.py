"""Record 10 s of `lostcargo up`, replay the camera into a fresh `lostcargo up --no-camera`: the
fused stixels of every frame both systems fused completely are the same."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from proto import ProtoError
from proto import messages as m
from proto import streams
from proto.schema import decode
from services.common.bus import BusOptions, open_session
from services.record.reader import open_recording
from tests.conftest import stop_processes, wait_for
from tests.system.test_pipeline import SYNTH_CACHE, UP_ARGS
from tests.system.up import start_up

pytestmark = [pytest.mark.integration, pytest.mark.slow]

# the system test's settings less the camera's (`up` refuses settings for a service it does not start)
_PAIRS = list(zip(UP_ARGS[::2], UP_ARGS[1::2]))
assert all(flag == "--set" for flag, _ in _PAIRS)
NO_CAMERA_ARGS = [x for flag, value in _PAIRS if not value.startswith("camera.") for x in (flag, value)]
FIELDS = m.STIXEL_INT_FIELDS + m.STIXEL_FLOAT_FIELDS


def _ready(up):
    wait_for(lambda: up.get("/readyz").status_code == 200, timeout=240, interval=0.5,
             what=f"/readyz of {up.name}")


def _services_alive(up):
    # without a camera no frame flows, so /readyz stays 503: wait for every service to be up instead
    wait_for(lambda: up.get("/readyz").json()["down"] == [], timeout=240, interval=0.5,
             what=f"every service of {up.name} up")


def _fused(frames: list[m.StixelFrame]) -> dict[int, m.StixelFrame]:
    """Frames every channel contributed to (a degraded one depends on timing, not on the data)."""
    return {f.header.frame_id: f for f in frames if not f.degraded}


def _record_up(procs, tmp_path):
    up = start_up(procs, tmp_path / "state1", *UP_ARGS, name="up1", timeout=120)
    _ready(up)
    out = tmp_path / "drive.mcap"
    rec = procs.lostcargo("record", "record", str(out), "--connect", up.hub, "--duration", "10",
                          "--streams", "camera.stereo,camera.frame,fusion.stixels", "--no-progress")
    assert rec.wait(timeout=60) == 0, procs.log("record")
    stop_processes([up.proc], timeout_s=30)
    with open_recording(out) as r:
        fused = [decode(msg.payload, m.StixelFrame) for msg in r.messages(["fusion.stixels"])]
        cameras = r.count(["camera.stereo"])
    complete = _fused(fused)
    assert len(complete) >= 5, [(f.header.frame_id, f.missing) for f in fused]
    return out, complete, cameras


def _replay_into_no_camera(procs, tmp_path, recording):
    up = start_up(procs, tmp_path / "state2", "--no-camera", *NO_CAMERA_ARGS, name="up2", timeout=120)
    _services_alive(up)
    got: list[m.StixelFrame] = []
    lock = threading.Lock()

    def on_fused(sample):
        try:
            f = decode(sample.payload.to_bytes(), m.StixelFrame)
        except ProtoError:
            return
        with lock:
            got.append(f)

    session = open_session(BusOptions(connect=[up.hub]))
    sub = session.declare_subscriber(streams.key("ego", "fusion.stixels"), on_fused)
    try:
        # at half the recorded rate: the test compares computation, a loaded machine must not degrade frames
        replay = procs.lostcargo("replay", "replay", str(recording), "--connect", up.hub, "--rate", "0.5",
                                 "--streams", "camera.stereo,camera.frame", "--no-progress")
        assert replay.wait(timeout=120) == 0, procs.log("replay")
        last = max(f.header.frame_id for f in decode_cameras(recording))
        # the last frame may end as a drop record on a loaded machine: then what was fused is compared
        try:
            wait_for(lambda: any(f.header.frame_id == last for f in got), timeout=30, what="last replayed frame fused")
        except AssertionError:
            pass
    finally:
        sub.undeclare()
        session.close()
    with lock:
        return list(got)


def decode_cameras(path):
    with open_recording(path) as r:
        return [decode(msg.payload, m.StereoFrame) for msg in r.messages(["camera.stereo"])]


def test_replay_into_up_no_camera_fuses_the_same_stixels(procs, tmp_path):
    SYNTH_CACHE.mkdir(exist_ok=True)
    recording, original, cameras = _record_up(procs, tmp_path)
    assert cameras >= 10
    received = _replay_into_no_camera(procs, tmp_path, recording)
    replayed = _fused(received)
    common = sorted(set(original) & set(replayed))
    assert len(common) >= max(5, len(original) // 2), (sorted(original), [(f.header.frame_id, f.missing)
                                                                           for f in received])
    for fid in common:
        a, b = original[fid], replayed[fid]
        assert a.method == b.method
        for name in FIELDS:
            assert np.array_equal(getattr(a, name), getattr(b, name)), (fid, name)
