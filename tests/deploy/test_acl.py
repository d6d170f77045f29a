"""The fleet's access control, derived from the profiles and the table of streams."""

from __future__ import annotations

from pathlib import Path

import pytest

from proto import streams
import json5
from services.deploy.acl import hub_of, render, router_acl
from services.deploy.profile import load_profile, parse_profile

REPO = Path(__file__).resolve().parents[2]
FLEET = [load_profile(REPO / "deploy" / "profiles" / f"{n}.toml") for n in ("central", "sensor", "gpu")]


def _denied(acl: dict, stream: str) -> set[str]:
    """Subjects a deny rule on ``stream``'s key applies to."""
    rules = {r["id"] for r in acl["rules"] if r["permission"] == "deny"
             and r["key_exprs"] == [streams.pattern("*", stream)]}
    return {s for p in acl["policies"] if set(p["rules"]) & rules for s in p["subjects"]}


def test_the_hub_refuses_config_from_every_other_node_and_camera_frames_from_all_but_the_sensor():
    acl = router_acl(FLEET, "central")
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert _denied(acl, "config") == {"sensor", "gpu"}  # the gateway runs on central
    assert _denied(acl, "camera.stereo") == {"central-local", "gpu"}
    assert _denied(acl, "uon.heatmap") == {"central-local", "sensor"}
    assert _denied(acl, "fusion.stixels") == {"sensor", "gpu"}
    assert _denied(acl, "status") == set()  # every service reports status
    config_rule = next(r for r in acl["rules"] if r["key_exprs"] == [streams.pattern("*", "config")])
    assert set(config_rule["messages"]) == {"put", "delete", "query"}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["sensor"] == {"id": "sensor", "cert_common_names": ["sensor"], "link_protocols": ["tls"]}
    assert subjects["central-local"]["interfaces"] == ["lo"]


def test_a_node_router_filters_its_own_processes_and_trusts_the_hub_link():
    acl = router_acl(FLEET, "gpu")
    assert _denied(acl, "config") == {"gpu-local"}
    assert _denied(acl, "camera.stereo") == {"gpu-local"}
    assert _denied(acl, "uon.stixels") == set()
    assert {s["id"] for s in acl["subjects"]} == {"gpu-local", "central"}


def test_hub_must_be_unique(tmp_path):
    other = parse_profile({"node": "x", "services": ["router"], "router": {"listen": ["tcp/127.0.0.1:7447"]}}, tmp_path)
    with pytest.raises(ValueError, match="exactly one"):
        hub_of([*FLEET, other])
    with pytest.raises(ValueError, match="not in the fleet"):
        router_acl(FLEET, "nobody")


@pytest.mark.parametrize("node", ["central", "sensor", "gpu"])
def test_shipped_router_configs_are_what_the_generator_makes(node):
    path = REPO / "deploy" / "zenoh" / f"router-{node}.json5"
    expected = render(REPO / "deploy" / "zenoh" / "router-tls.json5", FLEET, node)
    assert json5.loads(path.read_text()) == json5.loads(expected), \
        "regenerate: python -m services.deploy.acl deploy/profiles/*.toml --write deploy/zenoh"
