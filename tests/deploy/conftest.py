"""Fixtures of the multi-host tests: a lab of network namespaces and processes started inside its nodes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from proto.streams import HUB_ENDPOINT
from services.deploy.netns import Lab, Node, unavailable_reason
from tests.conftest import stop_processes

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
CLIENT_BUS = ["--mode", "client", "--connect", HUB_ENDPOINT,
              "--zenoh-config", str(REPO / "deploy/zenoh/client.json5")]


class Watcher:
    """JSON lines of a process's stdout, collected by a thread."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.events: list[dict] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            with self._lock:
                self.events.append(event)

    def snapshot(self) -> list[dict]:
        with self._lock:
            return list(self.events)

    def mark(self) -> int:
        return len(self.snapshot())

    def since(self, mark: int) -> list[dict]:
        return self.snapshot()[mark:]

    def wait(self, predicate, timeout: float, what: str, since: int = 0) -> float:
        """Seconds until ``predicate(events since mark)`` held; fails the test after ``timeout``."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if predicate(self.since(since)):
                return time.monotonic() - t0
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout}s waiting for {what}; last events: {self.snapshot()[-5:]}")


def alive(events: list[dict], service: str, kind: str = "put", instance: str | None = None) -> bool:
    return any(e.get("event") == "alive" and e.get("service") == service and e.get("kind") == kind
               and (instance is None or e.get("instance") == instance) for e in events)


def data(events: list[dict], stream: str, source: str | None = None) -> list[dict]:
    return [e for e in events if e.get("event") == "data" and e.get("stream") == stream
            and (source is None or e.get("source") == source)]


class LabProcesses:
    """Processes run inside lab nodes; logs per process; all stopped (TERM, then KILL) at teardown."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self._logs: list = []

    def start(self, node: Node, name: str, *args: str, stdout_pipe: bool = False,
              env: dict[str, str] | None = None) -> subprocess.Popen:
        log = open(self.logdir / f"{node.name}-{name}.log", "ab")
        self._logs.append(log)
        proc = subprocess.Popen([*node.exec_prefix(), PYTHON, *args], cwd=REPO,
                                stdout=subprocess.PIPE if stdout_pipe else log, stderr=log,
                                text=stdout_pipe, env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})
        self.procs.append((f"{node.name}-{name}", proc))
        return proc

    def lostcargo(self, node: Node, name: str, *args: str) -> subprocess.Popen:
        return self.start(node, name, "-m", "services.cli", *args)

    def watch(self, node: Node, *streams: str) -> Watcher:
        args = [a for s in streams for a in ("--stream", s)]
        return Watcher(self.start(node, "watch", "-m", "tests.deploy.watch_bus", *CLIENT_BUS, *args, stdout_pipe=True))

    def run(self, node: Node, name: str, *args: str, timeout: float = 60) -> list[dict]:
        """Run a process to its end and return the JSON lines it printed."""
        proc = self.start(node, name, *args, stdout_pipe=True)
        out, _ = proc.communicate(timeout=timeout)
        assert proc.returncode == 0, f"{name} exited {proc.returncode}: {self.log(node, name)}"
        return [json.loads(ln) for ln in out.splitlines() if ln.startswith("{")]

    def log(self, node: Node, name: str) -> str:
        path = self.logdir / f"{node.name}-{name}.log"
        return path.read_text(errors="replace")[-3000:] if path.exists() else ""

    def stop_all(self) -> None:
        stop_processes([p for _, p in self.procs])
        for log in self._logs:
            log.close()


def make_lab(request, tmp_path_factory, names: list[str]) -> tuple[Lab, LabProcesses]:
    reason = unavailable_reason()
    if reason:
        pytest.skip(f"multi-host tests need network namespaces: {reason}")
    lab = Lab.create(names)
    procs = LabProcesses(tmp_path_factory.mktemp("lab"))

    def cleanup() -> None:
        try:
            procs.stop_all()
        finally:
            lab.destroy()

    request.addfinalizer(cleanup)
    return lab, procs
