"""The shipped zenoh json5 files: zenoh accepts them, every key is one zenoh knows, the values we rely on."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

import json5

ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
FILES = sorted(ZENOH.glob("*.json5"))


def _missing(ours, loaded, path="") -> list[str]:
    """Paths of ``ours`` that zenoh's loaded config does not hold with the same value."""
    if isinstance(ours, dict):
        if not isinstance(loaded, dict):
            return [path]
        return [m for k, v in ours.items() for m in (_missing(v, loaded[k], f"{path}/{k}") if k in loaded else [f"{path}/{k}"])]
    if isinstance(ours, list):
        if not isinstance(loaded, list) or len(loaded) != len(ours):
            return [path]
        return [m for i, (a, b) in enumerate(zip(ours, loaded)) for m in _missing(a, b, f"{path}[{i}]")]
    return [] if ours == loaded else [f"{path} ({ours!r} became {loaded!r})"]


def test_there_are_router_peer_and_client_configs():
    names = {f.name for f in FILES}
    assert {"router.json5", "router-tls.json5", "peer.json5", "client.json5",
            "router-central.json5", "router-sensor.json5", "router-gpu.json5"} <= names


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_zenoh_loads_the_file_and_knows_every_key(path):
    conf = zenoh.Config.from_file(str(path))  # raises on unknown top-level keys
    doc = json5.loads(path.read_text())
    # zenoh drops some misspelt nested keys silently: everything we wrote must be in what it loaded
    assert _missing(doc, json.loads(str(conf))) == []
    assert json.loads(conf.get_json("mode")) == doc["mode"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 3000


@pytest.mark.parametrize("path", [p for p in FILES if "router" in p.name or "client" in p.name], ids=lambda p: p.name)
def test_routers_and_clients_use_explicit_endpoints_only(path):
    conf = zenoh.Config.from_file(str(path))
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False


@pytest.mark.parametrize("path", [p for p in FILES if p.name.startswith("router-")], ids=lambda p: p.name)
def test_tls_routers_demand_mutual_authentication(path):
    conf = zenoh.Config.from_file(str(path))
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert tls["root_ca_certificate"] and tls["listen_private_key"] and tls["connect_private_key"]


def test_a_misspelt_nested_key_is_caught():
    doc = {"connect": {"retry": {"period_init_msec": 5}}}
    conf = zenoh.Config.from_json5(json.dumps(doc))  # zenoh itself says nothing
    assert _missing(doc, json.loads(str(conf))) == ["/connect/retry/period_init_msec"]


