"""The shipped deployment files spell the defaults of proto/streams.py (files cannot import them)."""

import tomllib
from pathlib import Path

import json5
import pytest

from proto.streams import GATEWAY_HTTP, HUB_ENDPOINT
from services.deploy.profile import BusSection, GatewaySection, RouterSection

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


@pytest.mark.parametrize("path", sorted((DEPLOY / "zenoh").glob("*.json5")), ids=lambda p: p.name)
def test_zenoh_configs_use_the_hub_endpoint(path):
    cfg = json5.loads(path.read_text())
    endpoints = cfg.get("connect", {}).get("endpoints", []) + cfg.get("listen", {}).get("endpoints", [])
    loopback = [e for e in endpoints if e.startswith("tcp/127.0.0.1:") and not e.endswith(":0")]
    assert loopback in ([], [HUB_ENDPOINT]), (path.name, endpoints)


@pytest.mark.parametrize("path", sorted((DEPLOY / "profiles").glob("*.toml")), ids=lambda p: p.name)
def test_profiles_use_the_hub_endpoint_and_gateway_address(path):
    doc = tomllib.loads(path.read_text())
    assert doc["router"]["listen"][0] == HUB_ENDPOINT
    assert doc["bus"]["connect"] == [HUB_ENDPOINT]
    if "gateway" in doc:
        assert doc["gateway"]["http"] == GATEWAY_HTTP


def test_profile_sections_default_to_the_same_places():
    assert RouterSection().listen == [HUB_ENDPOINT] and BusSection().connect == [HUB_ENDPOINT]
    assert GatewaySection().http == GATEWAY_HTTP
