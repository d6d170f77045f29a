"""`lostcargo service NAME`: run one service process on the bus."""

from __future__ import annotations

import argparse
import json
import logging
import pathlib

from services.common.bus import add_bus_arguments, open_session, options_from_args
from services.common.runtime import run_service
from services.registry import PROCESSES, load_node

log = logging.getLogger("lostcargo.service")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(PROCESSES), help="which service")
    parser.add_argument("--config", default=None, metavar="FILE", help="service config as JSON (defaults otherwise)")
    parser.add_argument("--instance", default=None, help="instance name (default <host>-<pid>)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=JSON",
                        help="override one config field, e.g. --set rate_hz=5 (repeatable)")
    add_bus_arguments(parser)
    # service-specific convenience flags (e.g. camera --source) are translated by the node class
    parser.add_argument("--source", default=None, help="camera: synth | laf:DIR[:split]")
    parser.add_argument("--rate", type=float, default=None, help="camera: frames per second")
    parser.add_argument("--loop", action="store_true", default=None, help="camera: loop the source")


def load_config(args: argparse.Namespace) -> dict:
    """Config dict from --config FILE, then --set overrides, then the node's flags."""
    cfg: dict = {}
    if args.config:
        path = pathlib.Path(args.config)
        try:
            cfg = json.loads(path.read_text())
        except FileNotFoundError:
            raise SystemExit(f"config file {path} does not exist") from None
        except json.JSONDecodeError as exc:
            raise SystemExit(f"config file {path} is not JSON: {exc}") from None
    for item in args.set:
        field, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set expects FIELD=JSON, got {item!r}")
        try:
            cfg[field] = json.loads(value)
        except json.JSONDecodeError:
            cfg[field] = value
    return cfg


def run(args: argparse.Namespace) -> int:
    node_cls = load_node(args.name)
    cfg = load_config(args)
    flags = getattr(node_cls, "config_from_flags", None)
    if flags is not None:
        cfg.update(flags(args))
    try:
        config = node_cls.config_model.model_validate(cfg)
    except Exception as exc:  # pydantic ValidationError: say which field
        raise SystemExit(f"invalid {args.name} config: {exc}") from None
    opts = options_from_args(args)
    session = open_session(opts)
    service = node_cls(session, vehicle=opts.vehicle, instance=args.instance, config=config)
    log.info("%s/%s starting", args.name, service.instance)
    try:
        return run_service(service)
    except (OSError, ValueError) as exc:  # a source or model that cannot be opened: say what, exit non-zero
        log.error("%s cannot start: %s", args.name, exc)
        return 1
