"""`lostcargo foxglove`: a Foxglove WebSocket client sees our channels and gets the live image."""

from __future__ import annotations

import base64
import json
import struct
import threading

import cv2
import numpy as np
import pytest
import websocket

from proto.schema import encode
from tests.conftest import free_port, wait_for
from tests.record import frames

pytestmark = pytest.mark.integration

# the SDK speaks the Foxglove WebSocket protocol under its newer name; older servers used the first
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 1  # server binary opcode


def _connect(port: int, procs):
    def attempt():
        try:
            return websocket.create_connection(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, timeout=10)
        except OSError:
            assert procs.procs[-1][1].poll() is None, procs.log("foxglove")
            return None

    return wait_for(attempt, timeout=60, interval=0.2, what="the Foxglove WebSocket server")


def _advertised(ws) -> dict[str, dict]:
    channels: dict[str, dict] = {}
    while len(channels) < 5:
        msg = ws.recv()
        if isinstance(msg, str):
            body = json.loads(msg)
            if body.get("op") == "advertise":
                channels.update({c["topic"]: c for c in body["channels"]})
    return channels


def test_a_foxglove_client_gets_our_channels_and_the_live_image(router, procs, session):
    port = free_port()
    procs.lostcargo("foxglove", "foxglove", "--port", str(port), "--connect", router)
    ws = _connect(port, procs)
    try:
        channels = _advertised(ws)
        assert set(channels) == {"/foxglove/camera/left", "/foxglove/uon/stixels", "/foxglove/fpht/stixels",
                                 "/foxglove/fusion/stixels", "/foxglove/fusion/off_corridor"}
        image = channels["/foxglove/camera/left"]
        assert image["schemaName"] == "foxglove.CompressedImage" and image["encoding"] == "json"
        assert channels["/foxglove/fusion/stixels"]["schemaName"] == "foxglove.ImageAnnotations"
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": image["id"]}]}))
        pub = session.declare_publisher(frames.key("camera.stereo"))
        stop = threading.Event()

        def feed():  # until the server has registered the subscription, frames are not converted
            fid = 0
            while not stop.wait(0.1):
                pub.put(encode(frames.stereo(fid)))
                fid += 1

        feeder = threading.Thread(target=feed)
        feeder.start()
        try:
            while True:
                msg = ws.recv()
                if isinstance(msg, bytes) and msg[0] == MESSAGE_DATA:
                    break
        finally:
            stop.set()
            feeder.join()
    finally:
        ws.close()
    sub_id, _log_time = struct.unpack_from("<IQ", msg, 1)
    body = json.loads(msg[13:])
    assert sub_id == 7 and body["format"] == "jpeg"
    picture = cv2.imdecode(np.frombuffer(base64.b64decode(body["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert picture.shape == (frames.H, frames.W, 3)
