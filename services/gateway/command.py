"""`lostcargo gateway`: serve the FastAPI gateway (uvicorn) on the bus."""

from __future__ import annotations

import argparse
import logging
import os

from proto.streams import GATEWAY_HTTP
from services.common.bus import add_bus_arguments, options_from_args

log = logging.getLogger("lostcargo.gateway")


def parse_http(value: str) -> tuple[str, int]:
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"--http expects HOST:PORT, got {value!r}")
    return host.strip("[]"), int(port)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--http", type=parse_http, default=None, metavar="HOST:PORT",
                        help=f"address to serve on (default {GATEWAY_HTTP}, or LOSTCARGO_HTTP_HOST/PORT)")
    parser.add_argument("--state-dir", default=None, help="config store and token file (default ~/.local/state/lostcargo)")
    parser.add_argument("--require", action="append", default=None, metavar="SERVICE",
                        help="service /readyz waits for, repeatable (default: every required one of this build)")
    add_bus_arguments(parser)


def settings_error_text(exc) -> str:
    """A settings ``ValidationError`` as ``field: rule`` lines, never the refused value (a token)."""
    try:
        errors = exc.errors(include_input=False, include_url=False, include_context=False)
    except (AttributeError, TypeError):
        return type(exc).__name__  # not pydantic's: its text might carry the value
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'settings'}: {e['msg']}" for e in errors)


def lower_priority(increment: int) -> int:
    """Add ``increment`` to the niceness of every thread of this process; returns the new niceness.

    Linux keeps a niceness per thread and a new thread inherits its creator's, so the threads that
    exist already (numpy's pool, started at import) are set one by one, and the zenoh runtime and the
    server started afterwards inherit it: under load the pipeline's processes get the CPU first.
    """
    target = min(19, os.getpriority(os.PRIO_PROCESS, 0) + increment)
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # no /proc: the calling thread only
        tids = [0]
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, target)
        except OSError:  # the thread ended meanwhile
            pass
    return os.getpriority(os.PRIO_PROCESS, 0)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from services.gateway.main import create_app
    from services.gateway.settings import GatewaySettings
    from services.gateway.token import TokenFileError, resolve_token

    overrides: dict = {}
    if args.http:
        overrides["http_host"], overrides["http_port"] = args.http
    if args.state_dir:
        overrides["state_dir"] = args.state_dir
    if args.require:
        overrides["required_services"] = args.require
    try:
        settings = GatewaySettings(**overrides)
    except ValueError as exc:  # pydantic's ValidationError names the setting and the rule
        raise SystemExit(f"lostcargo gateway: invalid settings: {settings_error_text(exc)}") from None
    try:  # fail here, with the reason, rather than inside the server's startup
        resolve_token(settings.api_token.get_secret_value() if settings.api_token else None, settings.token_path)
    except TokenFileError as exc:
        raise SystemExit(f"lostcargo gateway: {exc}") from None
    from services.common.runtime import pin_threads

    pin_threads()  # the gateway's pools (the preview JPEG's OpenCV) sized like every process's
    niceness = lower_priority(settings.cpu_nice)
    bus = options_from_args(args)
    app = create_app(settings, bus)
    log.info("gateway serving on http://%s:%d (niceness %d)", settings.http_host, settings.http_port, niceness)
    # uvicorn's own cap on open connections backs up the guard's cap on requests in flight (idle
    # keep-alive connections count here too); it answers a bare 503 without Retry-After
    uvicorn.run(app, host=settings.http_host, port=settings.http_port, log_level="warning", access_log=False,
                limit_concurrency=settings.max_connections + 64, timeout_keep_alive=5)
    return 0
