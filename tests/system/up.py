"""Start `lostcargo up` as a real process on free ports, and talk to its gateway."""

from __future__ import annotations

import os
from dataclasses import dataclass

import httpx

from tests.conftest import free_port, wait_for

TOKEN = "system-test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@dataclass
class Up:
    proc: object
    url: str
    hub: str
    name: str

    def get(self, path: str, **kw):
        return httpx.get(self.url + path, timeout=10, **kw)

    def patch(self, path: str, body, auth: bool = True):
        return httpx.patch(self.url + path, json=body, headers=AUTH if auth else {}, timeout=15)

    def status(self) -> dict:
        return self.get("/status").json()

    def instances(self, service: str, up_only: bool = True) -> list[dict]:
        return [i for i in self.status()["instances"] if i["service"] == service and (i["up"] or not up_only)]


def start_up(procs, state_dir, *args: str, name: str = "up", timeout: float = 90) -> Up:
    hub = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    proc = procs.lostcargo(name, "up", "--hub", hub, "--http", f"127.0.0.1:{port}", "--state-dir", str(state_dir),
                           *args, env={"LOSTCARGO_API_TOKEN": TOKEN})
    up = Up(proc, f"http://127.0.0.1:{port}", hub, name)

    def live() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"lostcargo up exited with {proc.returncode}:\n{procs.log(name)[-4000:]}")
        try:
            return up.get("/livez").status_code == 200
        except httpx.HTTPError:
            return False

    wait_for(live, timeout=timeout, interval=0.2, what="gateway of lostcargo up")
    return up


def process_gone(pid: int) -> bool:
    """True once ``pid`` has exited (a zombie still answers kill(0): /proc says whether it is one)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] == "Z"
    except FileNotFoundError:
        return True
