"""Shared fixtures: a real zenoh router per test module and helpers to start real processes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PYTHON = sys.executable


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """Real OS processes started by a test; all are stopped (SIGTERM, then SIGKILL) at teardown."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, *args: str, env: dict | None = None) -> subprocess.Popen:
        log = open(self.logdir / f"{name}.log", "ab")
        proc = subprocess.Popen([PYTHON, *args], cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, **(env or {})}, start_new_session=True)
        self.procs.append((name, proc))
        return proc

    def lostcargo(self, name: str, *args: str, env: dict | None = None) -> subprocess.Popen:
        return self.start(name, "-m", "services.cli", *args, env=env)

    def log(self, name: str) -> str:
        path = self.logdir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def stop_all(self) -> None:
        stop_processes([p for _, p in self.procs])


def stop_processes(procs: list[subprocess.Popen], timeout_s: float = 10.0) -> None:
    """SIGTERM every running process, then SIGKILL what has not exited within ``timeout_s`` in all."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture
def procs(tmp_path):
    ps = Processes(tmp_path)
    yield ps
    ps.stop_all()


@pytest.fixture
def router(procs):
    """Endpoint of a freshly started `lostcargo router` on a free loopback port."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs.lostcargo("router", "router", "--listen", endpoint)
    host, port = endpoint.split("/")[1].split(":")
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        try:
            socket.create_connection((host, int(port)), timeout=0.2).close()
            return endpoint
        except OSError:
            time.sleep(0.1)
    raise RuntimeError(f"router did not come up: {procs.log('router')}")


@pytest.fixture
def session(router):
    """A zenoh session of the test itself, connected to the router."""
    from services.common.bus import BusOptions, open_session

    s = open_session(BusOptions(connect=[router]))
    yield s
    s.close()


def wait_for(predicate, timeout: float = 10.0, interval: float = 0.05, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")
