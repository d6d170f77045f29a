"""`lostcargo up --profile FILE` starts one node's processes from its profile."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from proto import messages as m
from proto import streams
from proto.schema import decode
from services.camera.laf import FrameRef, write_frame
from services.common.bus import BusOptions, open_session
from services.common.geometry import LAF_CAMERA_2048
from tests.conftest import free_port, wait_for

pytestmark = pytest.mark.integration


def test_a_node_profile_starts_its_router_and_services(tmp_path, procs):
    cam = LAF_CAMERA_2048.scaled(128)
    img = np.full((cam.height, cam.width, 3), 90, np.uint8)
    write_frame(tmp_path / "laf", "test", FrameRef("s", 1, 1), left=img, right=img, camera=cam)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    profile = tmp_path / "solo.toml"
    profile.write_text(f'''
node = "solo"
services = ["router", "camera"]
[router]
listen = ["{endpoint}"]
[bus]
mode = "client"
connect = ["{endpoint}"]
[service.camera]
args = ["--source", "laf:{tmp_path / 'laf'}:test", "--rate", "20", "--loop"]
''')
    procs.lostcargo("up", "up", "--profile", str(profile))
    statuses: dict[str, m.Status] = {}
    lock = threading.Lock()

    def on_status(sample):
        st = decode(sample.payload.to_bytes(), m.Status)
        with lock:
            statuses[st.service] = st

    session = wait_for(lambda: _open(endpoint), timeout=30, what="the profile's router")
    try:
        sub = session.declare_subscriber(streams.pattern("ego", "status"), on_status)
        wait_for(lambda: "camera" in statuses and statuses["camera"].frames_out > 5 and "supervisor" in statuses,
                 timeout=60, what="camera and supervisor status from the node")
        sub.undeclare()
    finally:
        session.close()
    assert statuses["camera"].instance == "solo"


def test_a_broken_profile_is_refused_with_the_reason(tmp_path, procs):
    profile = tmp_path / "bad.toml"
    profile.write_text('node = "x"\nservices = ["camera", "warp-drive"]\n')
    proc = procs.lostcargo("up", "up", "--profile", str(profile))
    assert proc.wait(timeout=30) == 2
    assert "warp-drive" in procs.log("up")


def _open(endpoint: str):
    import socket

    host, port = endpoint[4:].rsplit(":", 1)
    try:
        socket.create_connection((host, int(port)), timeout=0.2).close()
    except OSError:
        return None
    return open_session(BusOptions(connect=[endpoint]))
