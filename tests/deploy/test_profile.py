"""Node profiles: loading, validation errors, and the exact command lines `lostcargo up --profile` runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.cli import build_parser
from services.deploy.profile import ProfileError, load_profile, parse_profile, profile_commands
from services.registry import PROCESSES

REPO = Path(__file__).resolve().parents[2]
PROFILES = REPO / "deploy" / "profiles"


@pytest.mark.parametrize("name", ["central", "sensor", "gpu"])
def test_shipped_profiles_load_and_every_command_parses_with_the_cli(name):
    profile = load_profile(PROFILES / f"{name}.toml")
    assert profile.node == name
    cmds = profile_commands(profile, python="PY")
    assert [c.name for c in cmds] == profile.services  # router first, as listed
    parser = build_parser()
    for cmd in cmds:
        assert cmd.argv[:3] == ["PY", "-m", "services.cli"]
        args = parser.parse_args(cmd.argv[3:])  # every flag exists on the real sub-command
        assert args.command in ("router", "service", "gateway")
        for f in ("zenoh_config",):
            if getattr(args, f, None):
                assert Path(getattr(args, f)).exists()


def test_the_three_profiles_cover_every_process_once():
    services = [s for n in ("central", "sensor", "gpu") for s in load_profile(PROFILES / f"{n}.toml").services
                if s != "router"]
    assert sorted(services) == sorted([*PROCESSES, "gateway"])


def test_sensor_commands_are_exact():
    profile = load_profile(PROFILES / "sensor.toml")
    cmds = {c.name: c for c in profile_commands(profile, python="PY")}
    z = str(REPO / "deploy" / "zenoh")
    assert cmds["router"].argv == ["PY", "-m", "services.cli", "router", "--listen", "tcp/127.0.0.1:7447",
                                   "--connect", "tls/10.0.0.10:7447", "--zenoh-config", f"{z}/router-sensor.json5"]
    assert cmds["router"].ready_tcp == ("127.0.0.1", 7447)
    assert cmds["camera"].argv == ["PY", "-m", "services.cli", "service", "camera", "--instance", "sensor",
                                   "--mode", "client", "--vehicle", "ego", "--connect", "tcp/127.0.0.1:7447",
                                   "--zenoh-config", f"{z}/client.json5", "--source", "synth", "--loop"]


def _doc(**over):
    doc = {"node": "n1", "services": ["router", "stereo"], "router": {"listen": ["tcp/127.0.0.1:7447"]}}
    doc.update(over)
    return doc


def test_tls_section_becomes_router_patches_and_a_remote_gateway_is_allowed(tmp_path):
    doc = _doc(services=["router", "gateway"], tls={"root_ca": "ca.pem", "certificate": "n.pem", "private_key": "k.pem"},
               gateway={"http": "10.1.2.3:8080", "state_dir": "st"})
    p = parse_profile(doc, tmp_path)
    router, gateway = profile_commands(p, python="PY")
    patches = [router.argv[i + 1] for i, a in enumerate(router.argv) if a == "--cfg"]
    assert f'transport/link/tls/root_ca_certificate:{json.dumps(str(tmp_path / "ca.pem"))}' in patches
    assert "transport/link/tls/enable_mtls:true" in patches
    assert gateway.env == {"LOSTCARGO_ALLOW_REMOTE": "1"}
    assert gateway.argv[gateway.argv.index("--state-dir") + 1] == str(tmp_path / "st")


@pytest.mark.parametrize("over, words", [
    ({"services": ["router", "lidar"]}, ["unknown service", "lidar"]),
    ({"services": ["router", "stereo", "stereo"]}, ["repeat"]),
    ({"services": []}, ["services"]),
    ({"node": "a/b"}, ["node"]),
    ({"router": {"listen": ["127.0.0.1:7447"]}}, ["router.listen", "tcp/HOST:PORT"]),
    ({"router": {"listen": ["tcp/127.0.0.1:99999"]}}, ["port"]),
    ({"router": {"listen": ["tls/10.0.0.1:7447"]}}, ["[tls]"]),
    ({"bus": {"mode": "client", "listen": ["tcp/127.0.0.1:0"]}}, ["peer mode only"]),
    ({"bus": {"connect": ["tls/10.0.0.1:7447"]}}, ["loopback"]),
    ({"service": {"camera": {"args": []}}}, ["service.camera", "not in services"]),
    ({"gateway": {"http": "x"}}, ["gateway"]),
    ({"routr": {}}, ["routr"]),
    ({"router": {"zenoh_config": "nope.json5"}}, ["router.zenoh_config", "does not exist"]),
])
def test_bad_profiles_are_refused_naming_what_is_wrong(tmp_path, over, words):
    with pytest.raises(ProfileError) as exc:
        parse_profile(_doc(**over), tmp_path, source=tmp_path / "bad.toml")
    text = str(exc.value)
    assert "bad.toml" in text
    for w in words:
        assert w in text, text


def test_load_profile_reports_missing_files_and_bad_toml(tmp_path):
    with pytest.raises(ProfileError, match="does not exist"):
        load_profile(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("node = \n")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_profile(bad)


def test_cli_prints_the_commands(capsys):
    from services.deploy.profile import main

    assert main([str(PROFILES / "gpu.toml")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].startswith("lostcargo router --listen tcp/127.0.0.1:7447 --connect tls/10.0.0.10:7447")
    assert out[2].startswith("lostcargo service uon --instance gpu --mode client")


def test_a_top_level_source_key_is_refused(tmp_path):
    # e.g. someone meaning the camera's --source: it belongs in [service.camera] args
    with pytest.raises(ProfileError, match="source"):
        parse_profile(_doc(source="synth"), tmp_path)
