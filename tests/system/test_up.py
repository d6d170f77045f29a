"""`lostcargo up` as a real process: supervised services on a loopback hub, the gateway, clean stop.

Runs with two real services (stereo and fusion) so it needs no camera source or model; the whole
pipeline is exercised in test_pipeline.py.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from tests.conftest import wait_for
from tests.system.up import process_gone, start_up

pytestmark = pytest.mark.integration

NEEDED = ("stereo", "fusion")


def test_supervised_restarts_config_persistence_and_clean_stop(procs, tmp_path):
    up = start_up(procs, tmp_path / "state", "--only", "stereo", "--only", "fusion")
    wait_for(lambda: all(up.status()["services"].get(s, {}).get("up") for s in (*NEEDED, "gateway", "supervisor",
                                                                              "router")),
             timeout=60, what="stereo, fusion, gateway, supervisor and router up")
    log = procs.log("up")
    assert "gateway: http://" in log and "API token (for writes): $LOSTCARGO_API_TOKEN" in log
    assert " stereo | " in log and " fusion | " in log

    # a config change is acknowledged by fusion and kept
    r = up.patch("/config/fusion", {"p_thresh": 0.55})
    assert r.status_code == 200, r.text
    assert up.patch("/config/fusion", {"p_thresh": 0.6}, auth=False).status_code == 401

    # kill -9 of a service: down within 2 s, restarted by the supervisor, counted in /status
    # liveliness can show an instance before its first status message brings the pid
    wait_for(lambda: [i for i in up.instances("stereo") if i.get("pid")], timeout=10, what="stereo's pid in /status")
    (stereo,) = up.instances("stereo")
    os.kill(stereo["pid"], signal.SIGKILL)
    t0 = time.monotonic()
    wait_for(lambda: not up.status()["services"]["stereo"]["up"], timeout=2.0, interval=0.05, what="stereo down")
    assert time.monotonic() - t0 < 2.0
    wait_for(lambda: up.status()["services"]["stereo"]["restarts"] == 1
             and [i for i in up.instances("stereo") if i.get("pid")], timeout=60, what="stereo restarted")
    assert up.instances("stereo")[0]["pid"] != stereo["pid"]

    # kill -9 of the gateway: restarted, it serves the last accepted config from its store
    wait_for(lambda: [i for i in up.instances("gateway") if i.get("pid")], timeout=10, what="gateway's pid")
    (gw,) = up.instances("gateway")
    os.kill(gw["pid"], signal.SIGKILL)
    wait_for(lambda: process_gone(gw["pid"]), timeout=5, what="gateway gone")

    def gateway_back() -> bool:
        try:
            return up.get("/config/fusion").json()["config"]["p_thresh"] == 0.55
        except Exception:  # noqa: BLE001 - connection refused until it is back
            return False

    wait_for(gateway_back, timeout=60, interval=0.3, what="restarted gateway with the stored config")
    wait_for(lambda: up.status()["services"]["gateway"]["restarts"] == 1, timeout=10, what="gateway restart counted")
    wait_for(lambda: up.get("/config/fusion").json()["instances"], timeout=10, what="fusion seen by the new gateway")

    # SIGTERM: every child stops, up exits 0
    (sup,) = up.instances("supervisor")
    pids = [c["pid"] for c in sup["extra"]["children"].values() if c["pid"]]
    assert len(pids) == 4  # router, stereo, fusion, gateway
    up.proc.send_signal(signal.SIGTERM)
    assert up.proc.wait(timeout=30) == 0, procs.log("up")[-3000:]
    assert all(process_gone(p) for p in pids), pids
