"""The gateway's HTTP API in-process, on a real zenoh session shared with real Service objects."""

from __future__ import annotations

import json
import threading
import time

import cv2
import numpy as np

from proto import messages as m
from proto import streams
from proto.schema import encode
from services.fusion.config import FusionConfig
from tests.common.echo_service import EchoNode
from tests.conftest import wait_for
from tests.gateway.conftest import AUTH, InProcessService


def _cam(w: int = 64, h: int = 32) -> m.CameraModel:
    return m.CameraModel(fx=60.0, fy=60.0, u0=w / 2, v0=h / 2, baseline_m=0.2, height_m=1.2, pitch_rad=0.05,
                         width=w, height=h)


def camera_frame(fid: int, value: int = 90, w: int = 64, h: int = 32) -> m.StereoFrame:
    img = np.full((h, w, 3), value, np.uint8)
    img[:, : w // 2, 0] = 200  # left half reddish, so the JPEG is checked for channel order too
    return m.StereoFrame(header=m.Header("test", fid, time.time_ns()), camera=_cam(w, h), left=img, right=img)


def fused_frame(fid: int, distances=(12.0, float("inf")), degraded: bool = False) -> m.StixelFrame:
    n = len(distances)
    cols = {"u": [8 * i for i in range(n)], "width": [8] * n, "v_top": [10] * n, "v_bottom": [20] * n,
            "disparity": [1.0 if np.isfinite(d) else 0.0 for d in distances], "distance_m": list(distances),
            "confidence": [0.9] * n, "channels": [m.CHANNEL_UON | m.CHANNEL_FPHT] * n}
    return m.StixelFrame.from_columns(m.Header("test", fid, time.time_ns()), "fusion", 8, cols, method="prob",
                                      degraded=degraded, missing=["fpht"] if degraded else [])


def test_health_and_readiness(gateway, bus_session):
    client, state = gateway
    assert client.get("/livez").json() == {"ok": True}
    r = client.get("/readyz")
    assert r.status_code == 503 and r.json()["down"] == ["echo"]
    with InProcessService(EchoNode(bus_session, instance="t1")):
        wait_for(lambda: client.get("/status").json()["services"].get("echo", {}).get("up"), what="echo up")
        assert client.get("/readyz").status_code == 503  # alive, but no frame through it yet
        bus_session.put(streams.key("ego", "camera.stereo"), encode(camera_frame(1)))
        wait_for(lambda: client.get("/readyz").status_code == 200, what="ready once a frame went through")


def test_config_reads(gateway):
    client, _ = gateway
    allc = client.get("/config").json()["services"]
    assert allc["echo"] == {"service": "echo", "revision": 0, "config": {"gain": 1.0, "refuse_gain": -1.0},
                            "source": "default", "stamp_ns": None}
    assert allc["fusion"]["config"]["p_thresh"] == FusionConfig().p_thresh
    one = client.get("/config/echo").json()
    assert one["schema"]["properties"]["gain"]["maximum"] == 10.0
    r = client.get("/config/nosuch")
    assert r.status_code == 404 and "unknown service" in r.json()["detail"]


def test_writes_need_the_token(gateway):
    client, _ = gateway
    assert client.patch("/config/echo", json={"gain": 2.0}).status_code == 401
    r = client.patch("/config/echo", json={"gain": 2.0}, headers={"Authorization": "Bearer wrong-token-000000"})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert client.get("/config/history").json() == {"history": []}


def test_invalid_values_are_refused_naming_the_field(gateway):
    client, _ = gateway
    r = client.patch("/config/fusion", json={"p_thresh": 1.7}, headers=AUTH)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "p_thresh"]
    r = client.patch("/config/fusion", json={"no_such_field": 1}, headers=AUTH)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "no_such_field"]
    assert client.get("/config/history").json() == {"history": []}


def test_nobody_acknowledging_is_a_504_and_changes_nothing(gateway):
    client, _ = gateway
    r = client.patch("/config/fusion", json={"p_thresh": 0.6}, headers=AUTH)
    assert r.status_code == 504 and "acknowledged" in r.json()["detail"]["msg"]
    assert client.get("/config/fusion").json()["config"]["p_thresh"] == FusionConfig().p_thresh
    assert client.get("/config/history").json() == {"history": []}


def test_accepted_refused_and_reapplied_on_join(gateway, bus_session):
    client, _ = gateway
    echo = EchoNode(bus_session, instance="t1")
    with InProcessService(echo):
        wait_for(lambda: client.get("/status").json()["services"].get("echo", {}).get("up"), what="echo up")
        r = client.patch("/config/echo", json={"gain": 2.5}, headers=AUTH)
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["acked_by"] == ["t1"] and body["revision"] == 1 and body["config"]["gain"] == 2.5
        assert echo.config.gain == 2.5 and echo.config_revision == 1

        r = client.patch("/config/echo", json={"gain": 7.0}, headers=AUTH)  # EchoNode.on_config refuses 7
        assert r.status_code == 422 and r.json()["detail"][0]["type"] == "refused_by_service"
        assert echo.config.gain == 2.5
        assert [h["revision"] for h in client.get("/config/history").json()["history"]] == [1]
        assert client.get("/config/echo").json()["config"]["gain"] == 2.5

    # a new instance starts on its defaults; the gateway puts the stored config on it
    fresh = EchoNode(bus_session, instance="t2")
    assert fresh.config.gain == 1.0
    with InProcessService(fresh):
        wait_for(lambda: fresh.config.gain == 2.5, what="stored config re-applied to the joining instance")
        assert fresh.config_revision == 1


def test_status_shows_instances_up_then_down(gateway, bus_session):
    client, _ = gateway
    with InProcessService(EchoNode(bus_session, instance="t1")):
        wait_for(lambda: any(i["service"] == "echo" and i["up"] and i["pid"]
                             for i in client.get("/status").json()["instances"]), what="echo instance up")
    wait_for(lambda: not client.get("/status").json()["services"]["echo"]["up"], timeout=3, what="echo down")
    inst = [i for i in client.get("/status").json()["instances"] if i["service"] == "echo"]
    assert inst and not inst[0]["up"] and inst[0]["state"] == "stopping"


def test_detections_frames_and_metrics(gateway, bus_session):
    client, state = gateway
    assert client.get("/detections/latest").status_code == 404
    assert client.get("/frames/latest.jpg").status_code == 404  # asking subscribes to camera frames
    assert state.observer.preview_subscribed

    def frames_sent():
        for fid in (4, 5):
            bus_session.put(streams.key("ego", "camera.stereo"), encode(camera_frame(fid, value=40 * fid)))
        return state.observer.frame(4) is not None

    wait_for(frames_sent, what="camera frames buffered")
    bus_session.put(streams.key("ego", "fusion.stixels"), encode(fused_frame(5, degraded=True)))
    wait_for(lambda: client.get("/detections/latest").status_code == 200, what="fused frame")
    det = client.get("/detections/latest").json()
    assert det["frame_id"] == 5 and det["degraded"] and det["missing"] == ["fpht"] and det["count"] == 2
    assert det["stixels"][0]["distance_m"] == 12.0 and det["stixels"][1]["distance_m"] is None
    assert det["stixels"][0]["channels"] == ["uon", "fpht"]

    wait_for(lambda: client.get("/frames/latest.jpg?frame_id=4").status_code == 200, what="camera frame")
    r = client.get("/frames/latest.jpg", params={"frame_id": 4})
    assert r.headers["content-type"] == "image/jpeg" and r.headers["x-frame-id"] == "4"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)  # BGR
    assert img.shape == (32, 64, 3)
    assert abs(int(img[16, 5, 2]) - 200) < 12 and abs(int(img[16, 5, 0]) - 160) < 12  # red channel of the left half
    assert abs(int(img[16, 50, 2]) - 160) < 12
    assert client.get("/frames/latest.jpg").headers["x-frame-id"] == "5"

    text = client.get("/metrics").text
    assert "lostcargo_fused_frames_total 1" in text and "lostcargo_degraded_frames_total 1" in text
    assert 'lostcargo_stage_age_ms_count{stream="fusion.stixels"} 1' in text
    pipe = client.get("/status").json()["pipeline"]
    assert pipe["fused_frames"] == 1 and pipe["last_frame_id"] == 5


def test_camera_frames_are_received_only_while_the_preview_is_asked_for(gateway, bus_session):
    client, state = gateway
    obs = state.observer
    assert not obs.preview_subscribed  # nobody asked: the 2 MP frames do not come to the gateway
    bus_session.put(streams.key("ego", "camera.stereo"), encode(camera_frame(1)))
    time.sleep(0.3)
    assert obs.frame() is None
    wait_for(lambda: (bus_session.put(streams.key("ego", "camera.stereo"), encode(camera_frame(2))),
                      client.get("/frames/latest.jpg").status_code == 200)[1], what="a frame once asked for")
    assert obs.preview_subscribed and not obs.expire_preview()  # asked just now: kept
    assert obs.expire_preview(now=time.monotonic() + obs.preview_idle_s + 1)
    assert not obs.preview_subscribed and obs.frame() is None  # gone, and the stale frames with it
    before = obs.preview_subscriptions
    wait_for(lambda: (bus_session.put(streams.key("ego", "camera.stereo"), encode(camera_frame(3))),
                      client.get("/frames/latest.jpg").status_code == 200)[1], what="subscribed again")
    assert obs.preview_subscriptions == before + 1 and obs.frame().frame_id == 3


def test_garbage_is_counted_not_fatal(gateway, bus_session):
    client, state = gateway
    state.observer.want_preview()  # camera frames are received (and judged) while the preview is on
    for name in ("status", "fusion.stixels", "camera.stereo", "dropped", "uon.stixels"):
        s = streams.stream(name)
        k = streams.key("ego", name, **{p: "x" for p in s.parts})
        for payload in (b"", b"\x00" * 7, b"garbage that is not msgpack at all", encode(camera_frame(1))[:50]):
            bus_session.put(k, payload)
    wait_for(lambda: sum(client.get("/status").json()["pipeline"]["gateway_errors"].values()) >= 15,
             what="errors counted")
    bus_session.put(streams.key("ego", "fusion.stixels"), encode(fused_frame(9)))
    wait_for(lambda: client.get("/detections/latest").status_code == 200, what="real frame after garbage")
    assert client.get("/livez").status_code == 200


def test_stream_sends_detections_as_they_happen(gateway, bus_session):
    client, _ = gateway

    def later():
        time.sleep(0.5)
        bus_session.put(streams.key("ego", "fusion.stixels"), encode(fused_frame(77)))

    threading.Thread(target=later, daemon=True).start()
    events = []
    with client.stream("GET", "/stream", params={"max_s": 10}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        kind = None
        for line in r.iter_lines():
            if line.startswith("event: "):
                kind = line[7:]
            elif line.startswith("data: ") and kind == "detections":
                events.append(json.loads(line[6:]))
                break
    assert events and events[0]["frame_id"] == 77 and events[0]["count"] == 2


def test_a_change_merges_onto_what_the_service_runs(gateway, bus_session):
    # started with flags (gain 3) and nothing stored: the patch must not reset gain to its default
    client, _ = gateway
    echo = EchoNode(bus_session, instance="t1", config={"gain": 3.0})
    with InProcessService(echo):
        wait_for(lambda: client.get("/status").json()["services"].get("echo", {}).get("up"), what="echo up")
        cur = client.get("/config/echo").json()
        assert cur["config"]["gain"] == 3.0 and cur["source"] == "running:t1"
        r = client.patch("/config/echo", json={"refuse_gain": 5.0}, headers=AUTH)
        assert r.status_code == 200, r.text
        assert echo.config.gain == 3.0 and echo.config.refuse_gain == 5.0
        assert client.get("/config/echo").json()["source"] == "stored"
