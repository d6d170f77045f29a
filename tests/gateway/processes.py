"""Starting a real gateway process for the integration tests."""

from __future__ import annotations

import json

import httpx

from tests.conftest import free_port, wait_for
from tests.gateway.conftest import ECHO

TOKEN = "integration-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def start_gateway(procs, router: str, state_dir, name: str = "gateway", require=("echo",)) -> str:
    """Start ``lostcargo gateway`` on a free port; returns its base URL once /livez answers."""
    port = free_port()
    args = ["gateway", "--connect", router, "--http", f"127.0.0.1:{port}", "--state-dir", str(state_dir)]
    for r in require:
        args += ["--require", r]
    procs.lostcargo(name, *args, env={"LOSTCARGO_API_TOKEN": TOKEN, "LOSTCARGO_EXTRA_SERVICES": json.dumps(ECHO)})
    url = f"http://127.0.0.1:{port}"

    def live() -> bool:
        try:
            return httpx.get(url + "/livez", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    wait_for(live, timeout=30, what=f"gateway /livez ({procs.log(name)[-2000:]})")
    return url
