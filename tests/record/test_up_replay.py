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

NO_CAMERA_ARGS = [a for i, a in enumerate(UP_ARGS) if not (a.startswith("camera.") or
                                                           (a == "--set" and UP_ARGS[i + 1].startswith("camera.")))]
FIELDS = ("u", "width", "v_top", "v_bottom", "disparity", "confidence", "p_uon", "p_fpht", "channels")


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
                          "--streams", "camera.stereo,fusion.stixels", "--no-progress")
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
        replay = procs.lostcargo("replay", "replay", str(recording), "--connect", up.hub,
                                 "--streams", "camera.stereo", "--no-progress")
        assert replay.wait(timeout=120) == 0, procs.log("replay")
        last = max(f.header.frame_id for f in decode_cameras(recording))
        wait_for(lambda: any(f.header.frame_id == last for f in got), timeout=30, what="last replayed frame fused")
    finally:
        sub.undeclare()
        session.close()
    return _fused(got)


def decode_cameras(path):
    with open_recording(path) as r:
        return [decode(msg.payload, m.StereoFrame) for msg in r.messages(["camera.stereo"])]


def test_replay_into_up_no_camera_fuses_the_same_stixels(procs, tmp_path):
    SYNTH_CACHE.mkdir(exist_ok=True)
    recording, original, cameras = _record_up(procs, tmp_path)
    assert cameras >= 10
    replayed = _replay_into_no_camera(procs, tmp_path, recording)
    common = sorted(set(original) & set(replayed))
    assert len(common) >= max(5, len(original) // 2), (sorted(original), sorted(replayed))
    for fid in common:
        a, b = original[fid], replayed[fid]
        assert a.method == b.method
        for name in FIELDS:
            assert np.array_equal(getattr(a, name), getattr(b, name)), (fid, name)
