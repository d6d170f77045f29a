"""The request guard on a real server: 401 before the body, 413, 503 with Retry-After, 429, /metrics."""

from __future__ import annotations

import socket
import time

import httpx
import pytest

from services.gateway.guard import AuthThrottle
from tests.gateway.conftest import AUTH
from tests.gateway.served import served

WRONG = {"Authorization": "Bearer wrong-token-0000000000"}


def _raw(url: str, request: bytes, timeout: float = 5.0) -> bytes:
    """Send ``request`` and return what the server answers before it closes or goes quiet."""
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=timeout) as s:
        s.sendall(request)
        out = b""
        while b"\r\n\r\n" not in out:
            chunk = s.recv(65536)
            if not chunk:
                break
            out += chunk
        return out


def test_a_write_without_token_is_refused_before_its_body_is_read(tmp_path, bus_session):
    with served(tmp_path, bus_session) as (url, state):
        # 10 MB announced, not one byte of it sent: an answer can only come from the headers
        t0 = time.monotonic()
        head = _raw(url, b"PATCH /config/echo HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                         b"Content-Length: 10000000\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 401"), head
        assert b"www-authenticate: bearer" in head.lower()
        assert time.monotonic() - t0 < 3.0
        # malformed JSON without a token: 401, not the parser's 422
        r = httpx.patch(url + "/config/echo", content=b"{not json", headers={"Content-Type": "application/json"})
        assert r.status_code == 401
        assert state.guard_stats.refused["auth_failed"] == 2


def test_bodies_over_the_limit_get_413_declared_or_chunked(tmp_path, bus_session):
    with served(tmp_path, bus_session, max_body_bytes=64 * 1024) as (url, _):
        big = b'{"gain": 1.0, "pad": "' + b"x" * 70_000 + b'"}'
        r = httpx.patch(url + "/config/echo", content=big, headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code == 413 and "65536" in r.json()["detail"]

        def chunks():  # no Content-Length: httpx sends it chunked
            for _ in range(40):
                yield b"x" * 4096

        r = httpx.patch(url + "/config/echo", content=chunks(), headers={**AUTH, "Content-Type": "application/json"})
        assert r.status_code == 413
        assert "content-length" not in {k.lower() for k in r.request.headers}
        # under the limit the body reaches the app (nobody acknowledges: 504, not 413)
        r = httpx.patch(url + "/config/echo", json={"gain": 2.0}, headers=AUTH, timeout=10)
        assert r.status_code == 504
        metrics = httpx.get(url + "/metrics").text
        assert 'lostcargo_gateway_refused_total{reason="body_too_large"} 2' in metrics


def test_requests_over_the_cap_get_503_with_retry_after(tmp_path, bus_session):
    with served(tmp_path, bus_session, max_connections=2) as (url, _):
        with httpx.Client(timeout=10) as a, httpx.Client(timeout=10) as b:
            with a.stream("GET", url + "/stream", params={"max_s": 20}), \
                    b.stream("GET", url + "/stream", params={"max_s": 20}):
                r = httpx.get(url + "/status")
                assert r.status_code == 503 and r.headers["retry-after"] == "1"
        deadline = time.monotonic() + 5
        while httpx.get(url + "/livez").status_code != 200:  # the viewers' slots come back
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert 'lostcargo_gateway_refused_total{reason="connection_cap"} 1' in httpx.get(url + "/metrics").text


def test_failed_auth_is_rate_limited_per_client_and_counted(tmp_path, bus_session):
    with served(tmp_path, bus_session, auth_failures_max=3, auth_window_s=30.0) as (url, _):
        codes = [httpx.patch(url + "/config/echo", json={"gain": 2.0}, headers=WRONG).status_code for _ in range(4)]
        assert codes == [401, 401, 401, 429]
        r = httpx.patch(url + "/config/echo", json={"gain": 2.0}, headers=AUTH)  # even the right token waits
        assert r.status_code == 429 and 0 < int(r.headers["retry-after"]) <= 30
        assert httpx.get(url + "/status").status_code == 200  # reads are not writes
        metrics = httpx.get(url + "/metrics").text
        assert "lostcargo_gateway_auth_failures_total 3" in metrics
        assert "lostcargo_gateway_auth_throttled_total 2" in metrics


def test_throttle_window_and_clients_are_separate():
    now = [0.0]
    t = AuthThrottle(max_failures=2, window_s=10.0, clock=lambda: now[0])
    t.fail("a")
    now[0] = 4.0
    t.fail("a")
    assert t.retry_after("a") == pytest.approx(6.0) and t.retry_after("b") == 0.0
    now[0] = 10.5  # the first failure left the window
    assert t.retry_after("a") == 0.0
    t.fail("a")
    assert t.retry_after("a") == pytest.approx(3.5)


def test_throttle_keeps_a_bounded_number_of_clients():
    t = AuthThrottle(max_failures=1, window_s=60.0, max_clients=3, clock=lambda: 0.0)
    for c in "abcd":
        t.fail(c)
    assert t.retry_after("a") == 0.0 and all(t.retry_after(c) > 0 for c in "bcd")
