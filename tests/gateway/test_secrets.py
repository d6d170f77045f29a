"""The API token never reaches a console or a log: not on a refused start, not while serving."""

from __future__ import annotations

import httpx
import pytest

from tests.conftest import free_port, wait_for
from tests.gateway.processes import TOKEN, start_gateway

pytestmark = pytest.mark.integration

BAD = "tooShort-SeCrEt"  # 15 characters: one under the rule


def _exited(proc, timeout: float = 30.0) -> int:
    return proc.wait(timeout=timeout)


def test_a_refused_token_is_named_by_its_rule_not_its_value(procs, tmp_path):
    gw = procs.lostcargo("gateway", "--log-level", "DEBUG", "gateway", "--http", f"127.0.0.1:{free_port()}",
                         "--state-dir", str(tmp_path / "state"), env={"LOSTCARGO_API_TOKEN": BAD})
    assert _exited(gw) != 0
    up = procs.lostcargo("up", "--log-level", "DEBUG", "up", "--hub", f"tcp/127.0.0.1:{free_port()}",
                         "--http", f"127.0.0.1:{free_port()}", "--state-dir", str(tmp_path / "state2"),
                         env={"LOSTCARGO_API_TOKEN": BAD})
    assert _exited(up) != 0
    for name in ("gateway", "up"):
        text = procs.log(name)
        assert "at least 16 characters" in text and "api_token" in text, text
        assert BAD not in text and BAD.lower() not in text.lower(), text


def test_a_serving_gateway_logs_neither_its_token_nor_the_ones_tried(router, procs, tmp_path):
    url = start_gateway(procs, router, tmp_path / "state")
    wrong = "Wrong-Guess-Token-4242424242"
    assert httpx.patch(url + "/config/echo", json={"gain": 2.0},
                       headers={"Authorization": f"Bearer {wrong}"}).status_code == 401
    r = httpx.patch(url + "/config/echo", json={"gain": 2.0}, headers={"Authorization": f"Bearer {TOKEN}"},
                    timeout=10)
    assert r.status_code == 504  # accepted past auth; no echo instance to acknowledge
    wait_for(lambda: "lostcargo_gateway_auth_failures_total 1" in httpx.get(url + "/metrics").text,
             what="failure counted")
    procs.stop_all()
    text = procs.log("gateway") + procs.log("router")
    assert "gateway serving on" in text  # the log is there, and it is this process's
    assert TOKEN not in text and wrong not in text
