"""The container / unit health check against a real router, service and HTTP server."""

from __future__ import annotations

import http.server
import threading

import pytest

from services.deploy.healthcheck import check, main
from tests.conftest import free_port, wait_for

pytestmark = pytest.mark.integration


def test_service_target_follows_the_liveliness_token(router, procs, monkeypatch):
    monkeypatch.setenv("LOSTCARGO_CONNECT", router)
    proc = procs.start("echo", "-m", "tests.common.echo_service", "--connect", router)
    wait_for(lambda: check("service:echo")[0], timeout=20, interval=0.3, what="echo healthy")
    ok, why = check("service:stereo")
    assert not ok and "stereo" in why
    proc.terminate()
    proc.wait(timeout=10)
    wait_for(lambda: not check("service:echo")[0], timeout=10, interval=0.3, what="echo unhealthy after exit")


def test_tcp_and_http_targets(router):
    host, port = router.split("/")[1].split(":")
    assert check(f"tcp:{host}:{port}")[0]
    assert not check(f"tcp:127.0.0.1:{free_port()}")[0]

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            self.send_response(200 if self.path == "/livez" else 503)
            self.end_headers()

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        base = f"http://127.0.0.1:{server.server_address[1]}"
        assert check(f"{base}/livez") == (True, f"{base}/livez: HTTP 200")
        assert check(f"{base}/readyz")[0] is False
    finally:
        server.shutdown()


def test_exit_codes_and_bad_targets(monkeypatch, capsys):
    monkeypatch.delenv("LOSTCARGO_HEALTHCHECK", raising=False)
    assert main([]) == 1 and "LOSTCARGO_HEALTHCHECK" in capsys.readouterr().err
    assert main(["ftp://x"]) == 1 and "expected" in capsys.readouterr().err
    monkeypatch.setenv("LOSTCARGO_HEALTHCHECK", f"tcp:127.0.0.1:{free_port()}")
    assert main([]) == 1 and capsys.readouterr().out.startswith("unhealthy")
