"""The gateway as a real process on a real router, with a real service process beside it."""

from __future__ import annotations

import os
import signal
import time

import httpx
import numpy as np
import pytest

from proto import messages as m
from proto import streams
from proto.schema import decode, encode
from tests.conftest import wait_for
from tests.gateway.processes import AUTH, start_gateway

pytestmark = pytest.mark.integration


def _get(url: str, path: str):
    return httpx.get(url + path, timeout=5)


def _echo(url):
    return [i for i in _get(url, "/status").json()["instances"] if i["service"] == "echo"]


def test_config_kill_restart_and_gateway_restart(router, procs, session, tmp_path):
    url = start_gateway(procs, router, tmp_path / "state")
    echo = procs.start("echo", "-m", "tests.common.echo_service", "--connect", router)
    # up from its liveliness token; its pid comes with its first status message
    wait_for(lambda: any(i["up"] and i.get("pid") for i in _echo(url)), timeout=20, what="echo up in /status")

    r = httpx.patch(url + "/config/echo", json={"gain": 4.0}, headers=AUTH, timeout=10)
    assert r.status_code == 200, r.text
    assert r.json()["acked_by"] == ["t1"]
    assert httpx.patch(url + "/config/echo", json={"gain": 4.5}, timeout=10).status_code == 401
    bad = httpx.patch(url + "/config/echo", json={"gain": -1}, headers=AUTH, timeout=10)
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "gain"]

    # kill -9: the token goes with the process, /status says down well within 2 s
    os.kill(_echo(url)[0]["pid"], signal.SIGKILL)
    t0 = time.monotonic()
    wait_for(lambda: not any(i["up"] for i in _echo(url)), timeout=2.0, interval=0.05, what="echo down")
    down_after = time.monotonic() - t0
    assert down_after < 2.0

    # a new process of the service starts on defaults and gets the accepted config re-applied
    procs.start("echo2", "-m", "tests.common.echo_service", "--connect", router)

    def running_gain():
        replies = session.get(streams.key("ego", "config", service="echo"), timeout=2.0)
        acks = [decode(x.ok.payload.to_bytes(), m.ConfigAck) for x in replies if x.ok is not None]
        return acks and acks[0].config["gain"] == 4.0

    wait_for(running_gain, timeout=20, what="stored gain re-applied to the restarted echo")

    # the gateway itself restarted comes back with the last accepted config from its SQLite file
    gw = next(p for n, p in procs.procs if n == "gateway")
    gw.send_signal(signal.SIGTERM)
    gw.wait(timeout=15)
    url2 = start_gateway(procs, router, tmp_path / "state", name="gateway2")
    cfg = _get(url2, "/config/echo").json()
    assert cfg["config"]["gain"] == 4.0 and cfg["source"] == "stored" and cfg["revision"] == 1
    assert [h["revision"] for h in _get(url2, "/config/history").json()["history"]] == [1]
    assert echo.poll() is not None  # the killed one stays dead; echo2 is the one serving


def test_garbage_on_every_gateway_input(router, procs, session, tmp_path):
    url = start_gateway(procs, router, tmp_path / "state")
    gw = next(p for n, p in procs.procs if n == "gateway")
    rng = np.random.default_rng(5)
    keys = []
    for name, s in streams.STREAMS.items():
        if s.message is not None:
            keys.append(streams.key("ego", name, **{p: "junk" for p in s.parts}))
    deadline = time.monotonic() + 2.0
    sent = 0
    while time.monotonic() < deadline:
        for k in keys:
            session.put(k, bytes(rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8)))
            sent += 1
        time.sleep(0.01)
    assert gw.poll() is None, procs.log("gateway")
    wait_for(lambda: sum(_get(url, "/status").json()["pipeline"]["gateway_errors"].values()) > 0.5 * sent / len(keys),
             timeout=10, what="garbage counted")
    header = m.Header("t", 3, time.time_ns())
    session.put(streams.key("ego", "fusion.stixels"), encode(m.StixelFrame.empty(header, "fusion", 8)))
    wait_for(lambda: _get(url, "/detections/latest").status_code == 200, what="real frame after garbage")
    assert _get(url, "/detections/latest").json()["frame_id"] == 3
    # its own status on the bus counts the same errors
    seen = []
    sub = session.declare_subscriber(streams.pattern("ego", "status", service="gateway"),
                                     lambda s: seen.append(decode(s.payload.to_bytes(), m.Status)))
    try:
        wait_for(lambda: seen, timeout=5, what="gateway status")
        assert sum(seen[-1].errors.values()) > 0 and seen[-1].frames_in == 1
    finally:
        sub.undeclare()


def test_the_gateway_process_yields_the_cpu_to_the_pipeline(router, procs, tmp_path):
    url = start_gateway(procs, router, tmp_path / "state")
    def own_pid():
        return next((i["pid"] for i in _get(url, "/status").json()["instances"]
                     if i["service"] == "gateway" and i["pid"]), None)

    wait_for(own_pid, what="the gateway's own status in /status")
    pid = own_pid()
    base = os.getpriority(os.PRIO_PROCESS, 0)
    # every thread, the zenoh runtime's and the server's included, runs at the configured niceness
    tasks = os.listdir(f"/proc/{pid}/task")
    assert len(tasks) > 1
    assert {os.getpriority(os.PRIO_PROCESS, int(t)) for t in tasks} == {min(19, base + 10)}
