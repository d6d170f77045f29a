"""`lostcargo certs`: a CA and node certificates that chain to it, with the names zenoh checks."""

from __future__ import annotations

import stat

import pytest

from services.cli import main as cli
from services.deploy.certs import NodeSpec, describe, make_fleet, verify


def test_node_spec_parses_addresses_and_names():
    spec = NodeSpec.parse("central=10.0.0.10,central.lan, 10.0.0.11")
    assert spec.name == "central"
    assert spec.dns == ("central", "central.lan") and spec.ips == ("10.0.0.10", "10.0.0.11")
    for bad in ("", "a b", "x=not_a_host!"):
        with pytest.raises(ValueError):
            NodeSpec.parse(bad)


def test_fleet_certificates_chain_to_their_ca_only(tmp_path):
    fleet = make_fleet(tmp_path / "a", [NodeSpec.parse("central=10.77.0.1"), NodeSpec.parse("gpu")])
    other = make_fleet(tmp_path / "b", [NodeSpec.parse("gpu")])
    info = describe(fleet.cert("central"))
    assert info["subject"] == "CN = central" and info["issuer"] == "CN = lostcargo fleet CA"
    assert "DNS:central" in info["san"] and "IP Address:10.77.0.1" in info["san"]
    assert verify(fleet.cert("central"), fleet.ca_cert) and verify(fleet.cert("gpu"), fleet.ca_cert)
    assert not verify(other.cert("gpu"), fleet.ca_cert)
    assert stat.S_IMODE(fleet.key("gpu").stat().st_mode) == 0o600
    assert stat.S_IMODE(fleet.ca_key.stat().st_mode) == 0o600


def test_an_existing_ca_is_reused_for_new_nodes(tmp_path):
    first = make_fleet(tmp_path, [NodeSpec.parse("central")])
    ca_before = first.ca_cert.read_bytes()
    second = make_fleet(tmp_path, [NodeSpec.parse("sensor")])
    assert second.ca_cert.read_bytes() == ca_before
    assert verify(second.cert("sensor"), first.ca_cert)


def test_fleet_refuses_repeated_or_reserved_names(tmp_path):
    with pytest.raises(ValueError, match="repeat"):
        make_fleet(tmp_path, [NodeSpec.parse("a"), NodeSpec.parse("a")])
    with pytest.raises(ValueError, match="reserved"):
        make_fleet(tmp_path, [NodeSpec.parse("ca")])


def test_the_cli_command(tmp_path, capsys):
    assert cli(["certs", "--out", str(tmp_path), "central=10.0.0.10", "sensor"]) == 0
    out = capsys.readouterr().out
    assert "central:" in out and "IP Address:10.0.0.10" in out
    assert verify(tmp_path / "sensor.pem", tmp_path / "ca.pem")
    assert cli(["certs", "--out", str(tmp_path), "bad/name"]) == 2
    assert "bad/name" in capsys.readouterr().err
