"""`lostcargo up`: the hub router, every service and the gateway, supervised.

Each is a separate OS process (``python -m services.cli ...``) on a loopback zenoh network whose
hub is an embedded router. Ctrl-C or SIGTERM stops them all (services and gateway first, the hub
last).
"""

from __future__ import annotations

import argparse
import logging
import signal
import socket
import sys
import threading

from proto.streams import GATEWAY_HTTP, HUB_ENDPOINT
from services.common.bus import BusOptions, open_session
from services.common.runtime import thread_env
from services.up.supervisor import ChildSpec, RestartPolicy, Supervisor

log = logging.getLogger("lostcargo.up")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", default="synth", help="camera source: synth (default, looping) | laf:DIR[:split]")
    parser.add_argument("--http", default=GATEWAY_HTTP, metavar="HOST:PORT",
                        help=f"gateway address (default {GATEWAY_HTTP})")
    parser.add_argument("--hub", default=HUB_ENDPOINT, metavar="ENDPOINT", help=f"hub router endpoint (default {HUB_ENDPOINT})")
    parser.add_argument("--vehicle", default=None, help="vehicle name in the key expressions (default ego)")
    parser.add_argument("--state-dir", default=None,
                        help="state of this node for every process: config store, token, caches "
                             "(default $LOSTCARGO_STATE_DIR or ~/.local/state/lostcargo)")
    parser.add_argument("--only", action="append", default=None, metavar="SERVICE",
                        help="start only these services, repeatable (default every service)")
    parser.add_argument("--set", action="append", default=[], metavar="SERVICE.FIELD=JSON",
                        help="config override for one service, e.g. --set camera.rate_hz=5 (repeatable)")
    parser.add_argument("--no-camera", action="store_true",
                        help="every service but the camera: frames come from elsewhere, e.g. `lostcargo replay`")
    parser.add_argument("--no-gateway", action="store_true", help="do not start the gateway")
    parser.add_argument("--max-crashes", type=int, default=5, help="crashes within a minute before a service is given up")
    parser.add_argument("--profile", default=None, metavar="FILE",
                        help="start one node of a distributed deployment (deploy/profiles/*.toml); "
                             "its file gives services, endpoints and options (--source/--only/--set do not apply)")


def parse_endpoint(endpoint: str) -> tuple[str, int]:
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto not in ("tcp", "udp") or not host or not port.isdigit():
        raise ValueError(f"expected tcp/HOST:PORT, got {endpoint!r}")
    return host.strip("[]"), int(port)


def port_open(host: str, port: int) -> bool:
    try:
        socket.create_connection((host, port), timeout=0.2).close()
        return True
    except OSError:
        return False


def port_free(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
            return True
        except OSError:
            return False


def service_sets(items: list[str], services: list[str]) -> dict[str, list[str]]:
    """``SERVICE.FIELD=JSON`` items → ``--set FIELD=JSON`` arguments per service."""
    out: dict[str, list[str]] = {}
    for item in items:
        target, sep, value = item.partition("=")
        service, dot, fld = target.partition(".")
        if not sep or not dot or not fld:
            raise ValueError(f"--set expects SERVICE.FIELD=JSON, got {item!r}")
        if service not in services:
            raise ValueError(f"--set {item!r}: {service!r} is not started (services: {', '.join(services)})")
        out.setdefault(service, []).append(f"{fld}={value}")
    return out


def chosen_services(args: argparse.Namespace, known: list[str]) -> list[str]:
    """The services to start: ``--only`` or every known one, less the camera under ``--no-camera``."""
    return [s for s in (args.only or known) if not (args.no_camera and s == "camera")]


def build_children(args: argparse.Namespace, services: list[str], log_level: str) -> list[ChildSpec]:
    py = [sys.executable, "-m", "services.cli", "--log-level", log_level]
    # --state-dir is the node's state for every child (the gateway's store, the camera's cache)
    env = {"LOSTCARGO_STATE_DIR": str(args.state_dir)} if args.state_dir else {}
    env.update(thread_env())  # every child's thread pools sized in one place (services.common.runtime)
    vehicle = ["--vehicle", args.vehicle] if args.vehicle else []
    hub_host, hub_port = parse_endpoint(args.hub)
    children = [ChildSpec("router", [*py, "router", "--listen", args.hub],
                          ready=lambda: port_open(hub_host, hub_port), ready_timeout_s=30.0, env=env)]
    sets = service_sets(args.set, services)
    for name in services:
        argv = [*py, "service", name, "--connect", args.hub, *vehicle]
        if name == "camera":
            argv += ["--source", args.source, "--loop"]
        for s in sets.get(name, []):
            argv += ["--set", s]
        children.append(ChildSpec(name, argv, env=env))
    if not args.no_gateway:
        argv = [*py, "gateway", "--connect", args.hub, "--http", args.http, *vehicle]
        if args.state_dir:
            argv += ["--state-dir", args.state_dir]
        for name in services:
            argv += ["--require", name]
        children.append(ChildSpec("gateway", argv, env=env))
    return children


def profile_children(path: str, log_level: str) -> tuple[list[ChildSpec], BusOptions, list[str]]:
    """The processes of a node profile, in start order, and the bus options of up's own reporter."""
    from services.deploy.profile import load_profile, profile_commands

    profile = load_profile(path)
    children = []
    for cmd in profile_commands(profile, python=sys.executable, log_level=log_level):
        ready = (lambda h=cmd.ready_tcp[0], p=cmd.ready_tcp[1]: port_open(h, p)) if cmd.ready_tcp else None
        children.append(ChildSpec(cmd.name, cmd.argv, env=cmd.env, ready=ready))
    bus = profile.bus
    opts = BusOptions(mode=bus.mode, connect=list(bus.connect), listen=list(bus.listen),
                      config_file=str(bus.zenoh_config) if bus.zenoh_config else None, vehicle=profile.vehicle)
    return children, opts, [c.name for c in children]


def run_profile(args: argparse.Namespace) -> int:
    from services.deploy.profile import ProfileError

    log_level = logging.getLevelName(logging.getLogger().getEffectiveLevel())
    try:
        children, opts, names = profile_children(args.profile, log_level)
    except (ProfileError, OSError) as exc:
        print(f"lostcargo up: profile {args.profile}: {exc}", file=sys.stderr)
        return 2
    print(f"lostcargo up: node profile {args.profile}: {', '.join(names)}", flush=True)
    return supervise(Supervisor(children, RestartPolicy(max_crashes=args.max_crashes)), opts, [])


def supervise(supervisor: Supervisor, opts: BusOptions, banner: list[str]) -> int:
    """Start every child, report the supervisor's view on the bus, stop all on SIGINT / SIGTERM."""
    from services.up.reporter import SupervisorReporter

    stop = threading.Event()

    def on_signal(signum, _frame) -> None:
        log.info("signal %d: stopping every process", signum)
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    session = None
    reporter = None
    code = 0
    try:
        supervisor.start_all()
        session = open_session(opts)
        reporter = SupervisorReporter(session, opts.vehicle, supervisor)
        reporter.start()
        reporter.state = "running"
        for line in banner:
            print(line, flush=True)
        supervisor.run(stop)
    except RuntimeError as exc:
        print(f"lostcargo up: {exc}", file=sys.stderr)
        code = 1
    finally:
        # leave the bus before the hub goes, then stop the children (the hub last)
        if reporter is not None:
            reporter.close()
        if session is not None:
            session.close()
        supervisor.stop_all()
    return code


def run(args: argparse.Namespace) -> int:
    if args.profile:
        return run_profile(args)
    from services import registry
    from services.gateway.command import parse_http
    from services.gateway.settings import GatewaySettings
    from services.gateway.token import TOKEN_ENV, TokenFileError, resolve_token
    known = list(registry.PROCESSES)
    services = chosen_services(args, known)
    unknown = [s for s in services if s not in known]
    if unknown:
        print(f"lostcargo up: unknown service(s) {', '.join(unknown)}; known: {', '.join(known)}", file=sys.stderr)
        return 2
    hub_host, hub_port = parse_endpoint(args.hub)
    if port_open(hub_host, hub_port):
        print(f"lostcargo up: something already listens on {args.hub} (another lostcargo up?); "
              "stop it or pass --hub", file=sys.stderr)
        return 2
    log_level = logging.getLevelName(logging.getLogger().getEffectiveLevel())
    token_line = ""
    if not args.no_gateway:
        host, port = parse_http(args.http)
        if not port_free(host, port):
            print(f"lostcargo up: HTTP address {args.http} is in use; pass --http HOST:PORT", file=sys.stderr)
            return 2
        overrides = {"state_dir": args.state_dir} if args.state_dir else {}
        try:
            settings = GatewaySettings(http_host=host, http_port=port, **overrides)
        except ValueError as exc:
            print(f"lostcargo up: invalid gateway settings: {exc}", file=sys.stderr)
            return 2
        try:
            _, where = resolve_token(settings.api_token.get_secret_value() if settings.api_token else None,
                                     settings.token_path)
        except TokenFileError as exc:
            print(f"lostcargo up: {exc}", file=sys.stderr)
            return 2
        token_line = f"API token (for writes): {'$' + where if where == TOKEN_ENV else where}"

    try:
        children = build_children(args, services, log_level)
    except ValueError as exc:
        print(f"lostcargo up: {exc}", file=sys.stderr)
        return 2
    banner = [f"lostcargo up: {', '.join(services)} on {args.hub}"]
    if not args.no_gateway:
        banner += [f"gateway: http://{args.http}/  (status http://{args.http}/status)", token_line]
    opts = BusOptions(connect=[args.hub], vehicle=args.vehicle or BusOptions().vehicle)
    return supervise(Supervisor(children, RestartPolicy(max_crashes=args.max_crashes)), opts, banner)
