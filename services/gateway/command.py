"""`lostcargo gateway`: serve the FastAPI gateway (uvicorn) on the bus."""

from __future__ import annotations

import argparse
import logging

from services.common.bus import add_bus_arguments, options_from_args

log = logging.getLogger("lostcargo.gateway")


def parse_http(value: str) -> tuple[str, int]:
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"--http expects HOST:PORT, got {value!r}")
    return host.strip("[]"), int(port)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--http", type=parse_http, default=None, metavar="HOST:PORT",
                        help="address to serve on (default 127.0.0.1:8080, or LOSTCARGO_HTTP_HOST/PORT)")
    parser.add_argument("--state-dir", default=None, help="config store and token file (default ~/.local/state/lostcargo)")
    parser.add_argument("--require", action="append", default=None, metavar="SERVICE",
                        help="service /readyz waits for, repeatable (default: every required one of this build)")
    add_bus_arguments(parser)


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
    except ValueError as exc:  # pydantic's ValidationError names the setting
        raise SystemExit(f"lostcargo gateway: invalid settings: {exc}") from None
    try:  # fail here, with the reason, rather than inside the server's startup
        resolve_token(settings.api_token.get_secret_value() if settings.api_token else None, settings.token_path)
    except TokenFileError as exc:
        raise SystemExit(f"lostcargo gateway: {exc}") from None
    bus = options_from_args(args)
    app = create_app(settings, bus)
    log.info("gateway serving on http://%s:%d", settings.http_host, settings.http_port)
    uvicorn.run(app, host=settings.http_host, port=settings.http_port, log_level="warning", access_log=False)
    return 0
