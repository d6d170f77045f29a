"""Test fleets: node profiles written for a lab's addresses, pointing at the shipped zenoh configs."""

from __future__ import annotations

import json
from pathlib import Path

from proto.streams import HUB_ENDPOINT, HUB_PORT
from services.deploy.netns import Lab
from services.deploy.profile import ProcessCommand, load_profile, profile_commands
from tests.deploy.conftest import REPO, LabProcesses

ZENOH = REPO / "deploy" / "zenoh"


def _toml_list(items: list[str]) -> str:
    return json.dumps(items)


def write_profile(out: Path, node: str, services: list[str], listen: list[str], connect: list[str],
                  router_config: Path, tls: dict[str, Path] | None = None, extra: str = "") -> Path:
    text = [f'node = "{node}"', f"services = {_toml_list(services)}", "", "[router]",
            f"listen = {_toml_list(listen)}", f"connect = {_toml_list(connect)}", f'zenoh_config = "{router_config}"',
            "", "[bus]", 'mode = "client"', f"connect = {_toml_list([HUB_ENDPOINT])}",
            f'zenoh_config = "{ZENOH / "client.json5"}"']
    if tls:
        text += ["", "[tls]", *(f'{k} = "{v}"' for k, v in tls.items())]
    path = out / f"{node}.toml"
    path.write_text("\n".join(text) + "\n" + extra)
    return path


def star_profiles(lab: Lab, out: Path, hub: str, services: dict[str, list[str]], scheme: str = "tcp",
                  router_config=lambda node: ZENOH / "router.json5", tls=None, extra=None) -> dict[str, Path]:
    """One profile per lab node; ``hub`` listens on its lab address, the others dial it."""
    hub_ep = f"{scheme}/{lab[hub].address}:{HUB_PORT}"
    paths = {}
    for name in lab.nodes:
        listen = [HUB_ENDPOINT, *([hub_ep] if name == hub else [])]
        connect = [] if name == hub else [hub_ep]
        paths[name] = write_profile(out, name, services.get(name, ["router"]), listen, connect, router_config(name),
                                    tls(name) if tls else None, (extra or {}).get(name, ""))
    return paths


def start_profile(procs: LabProcesses, lab: Lab, node: str, profile: Path, only: list[str] | None = None
                  ) -> dict[str, ProcessCommand]:
    """Start a node's processes the way `lostcargo up --profile` does: the exact profile_commands argv."""
    started = {}
    for cmd in profile_commands(load_profile(profile), python="PY", log_level="INFO"):
        if only is not None and cmd.name not in only:
            continue
        assert cmd.argv[:3] == ["PY", "-m", "services.cli"]
        procs.start(lab[node], cmd.name, *cmd.argv[1:], env=cmd.env)
        started[cmd.name] = cmd
    return started

