"""systemd units generated from the node profiles: up to date, accepted by systemd, hardened, and
running exactly the profile's command lines."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from services.cli import build_parser
from services.deploy.profile import load_profile
from services.deploy.systemd import DEFAULT_ROOT, units

REPO = Path(__file__).resolve().parents[2]
NODES = ["central", "sensor", "gpu"]


def _profile(node):
    return load_profile(REPO / "deploy" / "profiles" / f"{node}.toml")


def _keys(text: str, key: str) -> list[str]:
    return [ln.split("=", 1)[1] for ln in text.splitlines() if ln.startswith(f"{key}=")]


@pytest.mark.parametrize("node", NODES)
def test_shipped_units_are_what_the_generator_makes(node):
    made = units(_profile(node))
    shipped = {p.name: p.read_text() for p in (REPO / "deploy" / "systemd" / node).iterdir()}
    assert shipped == made, f"regenerate: python -m services.deploy.systemd deploy/profiles/{node}.toml " \
                            f"--out deploy/systemd/{node}"


@pytest.mark.parametrize("node", NODES)
def test_each_unit_runs_the_profiles_command_hardened_with_a_restart_policy(node):
    profile = _profile(node)
    made = units(profile)
    assert set(made) == {f"lostcargo-{s}.service" for s in profile.services} | {"lostcargo.target"}
    parser = build_parser()
    for name, text in made.items():
        if name.endswith(".target"):
            continue
        for key, value in [("DynamicUser", "yes"), ("ProtectSystem", "strict"), ("NoNewPrivileges", "yes"),
                           ("Restart", "on-failure"), ("ProtectHome", "yes")]:
            assert _keys(text, key) == [value], f"{name}: {key}"
        (exec_start,) = _keys(text, "ExecStart")
        argv = shlex.split(exec_start)
        assert argv[:3] == [str(DEFAULT_ROOT / ".venv/bin/python"), "-m", "services.cli"]
        args = parser.parse_args(argv[3:])
        if getattr(args, "zenoh_config", None):
            rel = Path(args.zenoh_config).relative_to(DEFAULT_ROOT)
            assert (REPO / rel).exists()


def test_the_router_gets_its_tls_files_as_credentials():
    text = units(_profile("sensor"))["lostcargo-router.service"]
    creds = _keys(text, "LoadCredential")
    assert creds == ["ca.pem:/etc/lostcargo/tls/ca.pem", "node.pem:/etc/lostcargo/tls/node.pem",
                     "node-key.pem:/etc/lostcargo/tls/node-key.pem"]
    argv = shlex.split(_keys(text, "ExecStart")[0])
    assert "--cfg=transport/link/tls/listen_private_key:'%d/node-key.pem'" in argv
    assert "--connect" in argv and argv[argv.index("--connect") + 1] == "tls/10.0.0.10:7447"
    uon = units(_profile("gpu"))["lostcargo-uon.service"]
    assert "DeviceAllow=char-nvidia rw" in uon and "PrivateDevices=no" in uon


def test_systemd_accepts_the_units(tmp_path):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed")
    root = tmp_path / "root"
    (root / ".venv" / "bin").mkdir(parents=True)
    (root / ".venv" / "bin" / "python").symlink_to(sys.executable)
    for node in NODES:
        out = tmp_path / node
        out.mkdir()
        for name, text in units(_profile(node), root).items():
            (out / name).write_text(text)
        proc = subprocess.run(["systemd-analyze", "verify", "--man=no", *sorted(str(p) for p in out.iterdir())],
                              capture_output=True, text=True, cwd=out)
        assert proc.returncode == 0 and proc.stderr.strip() == "", f"{node}: {proc.stderr}"
