"""Node profiles: which lostcargo processes one compute node runs, and how they reach the bus.

A profile is a TOML file (stdlib ``tomllib``; relative paths in it are relative to the file)::

    node = "sensor"                      # node name; also the CN of its TLS certificate
    vehicle = "ego"
    services = ["router", "camera", "stereo", "fpht"]

    [router]                             # needed when "router" is listed
    listen = ["tcp/127.0.0.1:7447"]
    connect = ["tls/10.0.0.10:7447"]     # node routers dial the hub (central)
    zenoh_config = "../zenoh/router-sensor.json5"

    [bus]                                # how this node's services and gateway reach their router
    mode = "client"
    connect = ["tcp/127.0.0.1:7447"]
    zenoh_config = "../zenoh/client.json5"

    [tls]                                # optional: the router's certificate files
    root_ca = "/etc/lostcargo/tls/ca.pem"
    certificate = "/etc/lostcargo/tls/node.pem"
    private_key = "/etc/lostcargo/tls/node-key.pem"

    [gateway]                            # when "gateway" is listed
    http = "127.0.0.1:8080"

    [service.camera]                     # optional per-service extras
    args = ["--source", "synth", "--loop"]
    config = "camera.json"

:func:`load_profile` validates it (clear errors naming the file and field); :func:`profile_commands`
turns it into the exact command lines ``lostcargo up --profile FILE`` runs, router first.
``python -m services.deploy.profile FILE`` prints them.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import re
import shlex
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

from proto.streams import DEFAULT_VEHICLE, GATEWAY_HTTP, HUB_ENDPOINT
from services.registry import PROCESSES

EXTRA_PROCESSES = ("router", "gateway")
_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic|ws|unixsock-stream)/(.+)$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,62}$")


class ProfileError(ValueError):
    """A profile that cannot be used; the message names the file and the field."""


def known_processes() -> list[str]:
    return [*PROCESSES, *EXTRA_PROCESSES]


def check_endpoint(value: str) -> str:
    """``proto/host:port`` (port 0 = ephemeral) for tcp/tls/udp/quic/ws, a path for unixsock-stream."""
    match = _ENDPOINT.match(value)
    if not match:
        raise ValueError(f"endpoint {value!r} must look like tcp/HOST:PORT or tls/HOST:PORT")
    proto, rest = match.groups()
    if proto == "unixsock-stream":
        return value
    host, sep, port = rest.partition("#")[0].rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"endpoint {value!r} needs HOST:PORT with a port 0-65535")
    return value


def _endpoints(values: list[str]) -> list[str]:
    return [check_endpoint(v) for v in values]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RouterSection(_Section):
    listen: list[str] = Field(default_factory=lambda: [HUB_ENDPOINT], min_length=1)
    connect: list[str] = Field(default_factory=list)
    zenoh_config: Path | None = None

    _check = field_validator("listen", "connect")(lambda cls, v: _endpoints(v))


class BusSection(_Section):
    mode: Literal["peer", "client"] = "client"
    connect: list[str] = Field(default_factory=lambda: [HUB_ENDPOINT], min_length=1)
    listen: list[str] = Field(default_factory=list, description="peer mode only")
    zenoh_config: Path | None = None

    _check = field_validator("listen", "connect")(lambda cls, v: _endpoints(v))

    @model_validator(mode="after")
    def _listen_only_for_peers(self) -> "BusSection":
        if self.mode == "client" and self.listen:
            raise ValueError("bus.listen applies to peer mode only (a client does not listen)")
        return self


class TlsSection(_Section):
    root_ca: Path
    certificate: Path
    private_key: Path
    mutual: bool = True
    verify_name_on_connect: bool = True


class GatewaySection(_Section):
    http: str = GATEWAY_HTTP
    state_dir: Path | None = None
    require: list[str] | None = None  # services /readyz waits for; default every service of the fleet

    @field_validator("http")
    @classmethod
    def _host_port(cls, v: str) -> str:
        host, sep, port = v.rpartition(":")
        if not sep or not host or not port.isdigit():
            raise ValueError(f"gateway.http expects HOST:PORT, got {v!r}")
        return v

    @property
    def remote(self) -> bool:
        host = self.http.rpartition(":")[0].strip("[]")
        if host == "localhost":
            return False
        try:
            return not ipaddress.ip_address(host).is_loopback
        except ValueError:
            return True


class ServiceSection(_Section):
    args: list[str] = Field(default_factory=list, description="extra arguments of `lostcargo service NAME`")
    config: Path | None = None
    set: list[str] = Field(default_factory=list, description="FIELD=JSON overrides")


class Profile(_Section):
    node: str
    vehicle: str = DEFAULT_VEHICLE
    services: list[str] = Field(min_length=1)
    router: RouterSection | None = None
    bus: BusSection = Field(default_factory=BusSection)
    tls: TlsSection | None = None
    gateway: GatewaySection | None = None
    service: dict[str, ServiceSection] = Field(default_factory=dict, description="[service.NAME] tables")
    _source: Path | None = PrivateAttr(None)  # the file it was read from

    @field_validator("node", "vehicle")
    @classmethod
    def _safe_name(cls, v: str) -> str:
        if not _NAME.match(v):
            raise ValueError(f"{v!r} may hold letters, digits, '_', '-', '.' (1-63 characters)")
        return v

    @field_validator("services")
    @classmethod
    def _known(cls, v: list[str]) -> list[str]:
        known = known_processes()
        unknown = [s for s in v if s not in known]
        if unknown:
            raise ValueError(f"unknown service(s) {unknown}; known: {', '.join(known)}")
        if len(set(v)) != len(v):
            raise ValueError(f"services repeat: {v}")
        return v

    @model_validator(mode="after")
    def _sections_match_services(self) -> "Profile":
        if "router" in self.services and self.router is None:
            self.router = RouterSection()
        if "router" not in self.services and self.router is not None:
            raise ValueError("a [router] section is given but 'router' is not in services")
        if "gateway" in self.services and self.gateway is None:
            self.gateway = GatewaySection()
        if "gateway" not in self.services and self.gateway is not None:
            raise ValueError("a [gateway] section is given but 'gateway' is not in services")
        stray = sorted(set(self.service) - set(self.services))
        if stray:
            raise ValueError(f"[service.{stray[0]}] is given but {stray[0]!r} is not in services")
        for name in self.service:
            if name in EXTRA_PROCESSES:
                raise ValueError(f"[service.{name}]: use the [{name}] section instead")
        uses_tls = any(e.startswith("tls/") for e in (self.router.listen + self.router.connect if self.router else []))
        if uses_tls and self.tls is None and not self._config_has_tls():
            raise ValueError("the router uses tls/ endpoints but there is no [tls] section and its "
                             "zenoh_config names no certificates")
        if any(e.startswith("tls/") for e in self.bus.connect):
            raise ValueError("bus.connect should reach the node's own router over tcp on loopback; "
                             "only routers hold TLS identities")
        return self

    def _config_has_tls(self) -> bool:
        if self.router is None or self.router.zenoh_config is None:
            return False
        try:
            import json5

            doc = json5.loads(Path(self.router.zenoh_config).read_text())
        except OSError:
            return True  # a missing file is reported on its own
        except ValueError:
            return False
        tls = doc.get("transport", {}).get("link", {}).get("tls", {})
        return bool(tls.get("root_ca_certificate"))

    @property
    def source(self) -> Path | None:
        return self._source

    @property
    def data_services(self) -> list[str]:
        """The services of the registry this node runs (not router / gateway), in profile order."""
        return [s for s in self.services if s in PROCESSES]

    def options(self, name: str) -> ServiceSection:
        return self.service.get(name, ServiceSection())


_PATH_FIELDS = {
    "router": ["zenoh_config"], "bus": ["zenoh_config"], "tls": ["root_ca", "certificate", "private_key"],
    "gateway": ["state_dir"],
}


def _resolve_paths(doc: dict, base: Path) -> None:
    for section, keys in _PATH_FIELDS.items():
        sec = doc.get(section)
        if isinstance(sec, dict):
            for k in keys:
                if isinstance(sec.get(k), str):
                    sec[k] = str((base / sec[k]).resolve()) if not Path(sec[k]).is_absolute() else sec[k]
    for opts in (doc.get("service") or {}).values():
        if isinstance(opts, dict) and isinstance(opts.get("config"), str) and not Path(opts["config"]).is_absolute():
            opts["config"] = str((base / opts["config"]).resolve())


def _error_text(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in exc.errors())


def parse_profile(doc: dict, base: Path, source: Path | None = None, check_files: bool = True) -> Profile:
    """Validate a profile already read into a dict; relative paths are taken from ``base``."""
    doc = json.loads(json.dumps(doc, default=str))  # a deep copy we may edit
    if isinstance(doc.get("services"), dict):
        raise ProfileError(f"{source or 'profile'}: 'services' is the list of names; per-service tables are [service.NAME]")
    _resolve_paths(doc, base)
    try:
        profile = Profile.model_validate(doc)
    except ValidationError as exc:
        raise ProfileError(f"{source or 'profile'}: {_error_text(exc)}") from None
    profile._source = source
    for path in _missing_files(profile) if check_files else []:
        raise ProfileError(f"{source or 'profile'}: {path[0]} names {path[1]}, which does not exist")
    return profile


def _missing_files(p: Profile) -> list[tuple[str, Path]]:
    out = []
    for label, path in [("router.zenoh_config", p.router.zenoh_config if p.router else None),
                        ("bus.zenoh_config", p.bus.zenoh_config)]:
        if path is not None and not path.exists():
            out.append((label, path))
    for name, opts in p.service.items():
        if opts.config is not None and not opts.config.exists():
            out.append((f"service.{name}.config", opts.config))
    return out  # TLS files are checked at start (they usually live only on the vehicle)


def load_profile(path: str | Path, check_files: bool = True) -> Profile:
    """Read and validate a profile file; raises :class:`ProfileError` with the file and field."""
    path = Path(path)
    try:
        raw = path.read_text()
    except FileNotFoundError:
        raise ProfileError(f"profile {path} does not exist") from None
    try:
        doc = tomllib.loads(raw)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML: {exc}") from None
    return parse_profile(doc, path.resolve().parent, path, check_files)


@dataclass
class ProcessCommand:
    """One process to start: its name, exact argv, extra environment and, for the router, where it listens."""

    name: str
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)
    ready_tcp: tuple[str, int] | None = None  # host, port that accepts connections once it is up

    def shell(self) -> str:
        env = " ".join(f"{k}={shlex.quote(v)}" for k, v in self.env.items())
        return (env + " " if env else "") + shlex.join(self.argv)


def tls_patches(tls: TlsSection) -> list[str]:
    """``--cfg`` patches pointing zenoh's TLS at the profile's certificate files."""
    values = {
        "root_ca_certificate": str(tls.root_ca),
        "listen_certificate": str(tls.certificate),
        "listen_private_key": str(tls.private_key),
        "connect_certificate": str(tls.certificate),
        "connect_private_key": str(tls.private_key),
        "enable_mtls": tls.mutual,
        "verify_name_on_connect": tls.verify_name_on_connect,
    }
    return [f"transport/link/tls/{k}:{json.dumps(v)}" for k, v in values.items()]


def _ready_tcp(endpoints: list[str]) -> tuple[str, int] | None:
    for e in endpoints:
        if e.startswith("tcp/"):
            host, _, port = e[4:].partition("#")[0].rpartition(":")
            if int(port):
                return host.strip("[]"), int(port)
    return None


def profile_commands(profile: Profile, python: str = sys.executable, log_level: str | None = None) -> list[ProcessCommand]:
    """The processes of ``profile`` in start order (router, services, gateway), each with its exact argv."""
    cli = [python, "-m", "services.cli", *(["--log-level", log_level] if log_level else [])]
    out: list[ProcessCommand] = []
    if profile.router is not None:
        r = profile.router
        argv = [*cli, "router"]
        for e in r.listen:
            argv += ["--listen", e]
        for e in r.connect:
            argv += ["--connect", e]
        if r.zenoh_config:
            argv += ["--zenoh-config", str(r.zenoh_config)]
        if profile.tls is not None:
            for patch in tls_patches(profile.tls):
                argv += ["--cfg", patch]
        out.append(ProcessCommand("router", argv, ready_tcp=_ready_tcp(r.listen)))
    bus = ["--mode", profile.bus.mode, "--vehicle", profile.vehicle]
    for e in profile.bus.connect:
        bus += ["--connect", e]
    for e in profile.bus.listen:
        bus += ["--listen", e]
    if profile.bus.zenoh_config:
        bus += ["--zenoh-config", str(profile.bus.zenoh_config)]
    for name in profile.data_services:
        opts = profile.options(name)
        argv = [*cli, "service", name, "--instance", profile.node, *bus]
        if opts.config:
            argv += ["--config", str(opts.config)]
        for s in opts.set:
            argv += ["--set", s]
        argv += opts.args
        out.append(ProcessCommand(name, argv))
    if profile.gateway is not None:
        g = profile.gateway
        argv = [*cli, "gateway", "--http", g.http, *bus]
        if g.state_dir:
            argv += ["--state-dir", str(g.state_dir)]
        for s in g.require or []:
            argv += ["--require", s]
        env = {"LOSTCARGO_ALLOW_REMOTE": "1"} if g.remote else {}
        out.append(ProcessCommand("gateway", argv, env=env))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.deploy.profile",
                                     description="validate node profiles and print the commands they start")
    parser.add_argument("profiles", nargs="+", type=Path)
    parser.add_argument("--python", default="lostcargo", help="program to show in front (default: lostcargo)")
    args = parser.parse_args(argv)
    code = 0
    for path in args.profiles:
        try:
            profile = load_profile(path)
        except ProfileError as exc:
            print(f"error: {exc}", file=sys.stderr)
            code = 1
            continue
        print(f"# {path}: node {profile.node}, {', '.join(profile.services)}")
        for cmd in profile_commands(profile, python="PYTHON"):
            if args.python == "lostcargo":
                cmd.argv = ["lostcargo", *cmd.argv[3:]]
            else:
                cmd.argv = [args.python, *cmd.argv[1:]]
            print(cmd.shell())
    return code


if __name__ == "__main__":
    raise SystemExit(main())
