"""`network` bench section: 1024×512 stereo frames between two nodes (network namespaces) over zenoh.

Layout as deployed: sender → its node's router (loopback) → the link (veth + bridge) → the other
node's router → receiver (loopback); once over plain TCP, once over mutual TLS. Latency is measured
on paced frames (20 Hz), throughput on a flood; figures are medians / percentiles with their counts.
Needs root and ``ip netns`` (returns ``{"skipped": reason}`` otherwise).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from proto.streams import HUB_PORT
from services.deploy.netns import Lab, unavailable_reason
from services.deploy.profile import TlsSection, tls_patches

ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
PORT = HUB_PORT  # each lab node's router listens where a deployed node's would
# namespaces of one host share /dev/shm: left on, zenoh would hand the frames over in shared memory
# and only descriptors would cross the link. Separate machines cannot, so the bench turns it off.
NO_SHM = ["--cfg", "transport/shared_memory/enabled:false"]


def _wait_listening(lab: Lab, node: str, port: int, timeout: float = 20.0) -> None:
    probe = ("import socket,sys\ns=socket.socket()\ns.settimeout(0.2)\n"
             f"sys.exit(s.connect_ex(('127.0.0.1',{port})))")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if subprocess.run([*lab[node].exec_prefix(), sys.executable, "-c", probe]).returncode == 0:
            return
        time.sleep(0.2)
    raise RuntimeError(f"the router in {node} did not come up")


def _router_argv(lab: Lab, node: str, tls: TlsSection | None) -> list[str]:
    config = str(ZENOH / ("router-tls.json5" if tls else "router.json5"))
    patches = [a for p in (tls_patches(tls) if tls else []) for a in ("--cfg", p)]
    return [*lab[node].exec_prefix(), sys.executable, "-m", "services.cli", "--log-level", "WARNING", "router",
            "--zenoh-config", config, *patches, *NO_SHM, "--listen", f"tcp/127.0.0.1:{PORT}"]


def _variant(lab: Lab, scheme: str, tls: dict[str, TlsSection] | None, frames_paced: int, frames_flood: int) -> dict:
    """Routers in a (the hub) and b over ``scheme``; each presents its own certificate when ``tls``."""
    hub = f"{scheme}/{lab['a'].address}:{PORT}"
    routers = [
        subprocess.Popen([*_router_argv(lab, "a", tls and tls["a"]), "--listen", hub],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        subprocess.Popen([*_router_argv(lab, "b", tls and tls["b"]), "--connect", hub],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
    ]
    try:
        _wait_listening(lab, "a", PORT)
        _wait_listening(lab, "b", PORT)
        out = subprocess.run([*lab["a"].exec_prefix(), sys.executable, "-m", "services.deploy.bench_receiver",
                              "--connect", f"tcp/127.0.0.1:{PORT}", "--sender-netns", lab["b"].netns,
                              "--frames-paced", str(frames_paced), "--frames-flood", str(frames_flood)],
                             capture_output=True, text=True, timeout=300)
        if out.returncode != 0:
            raise RuntimeError(f"network bench receiver failed: {out.stderr[-2000:]}")
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        for r in routers:
            r.terminate()
        for r in routers:
            try:
                r.wait(timeout=10)
            except subprocess.TimeoutExpired:
                r.kill()


def bench_network(frames_paced: int = 60, frames_flood: int = 100) -> dict:
    reason = unavailable_reason()
    if reason:
        return {"skipped": reason}
    from services.deploy.certs import NodeSpec, make_fleet

    out: dict = {"frame": "1024x512 RGB stereo pair, 3.1 MB payload",
                 "path": "sender -> router (node b) -> veth/bridge -> router (node a) -> receiver"}
    with tempfile.TemporaryDirectory(prefix="lostcargo-netbench-") as tmp, Lab.create(["a", "b"]) as lab:
        fleet = make_fleet(Path(tmp), [NodeSpec.parse(f"a={lab['a'].address}"), NodeSpec.parse("b")])
        out["tcp"] = _variant(lab, "tcp", None, frames_paced, frames_flood)
        tls = {n: TlsSection(root_ca=fleet.ca_cert, certificate=fleet.cert(n), private_key=fleet.key(n)) for n in "ab"}
        out["tls"] = _variant(lab, "tls", tls, frames_paced, frames_flood)
    return out
