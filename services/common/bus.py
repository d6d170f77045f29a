"""The zenoh session every process opens, built from CLI flags, environment and an optional file.

Default: peer mode on loopback — connect to the hub endpoint (:data:`proto.streams.HUB_ENDPOINT`, the router that
``lostcargo up`` starts), listen on an ephemeral loopback port, multicast scouting off. Environment
variables ``LOSTCARGO_MODE``, ``LOSTCARGO_CONNECT`` (comma separated), ``LOSTCARGO_LISTEN``,
``LOSTCARGO_ZENOH_CONFIG`` and ``LOSTCARGO_VEHICLE`` set the same things as the flags; flags win.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from dataclasses import dataclass, field
from typing import Literal

import zenoh

from proto.streams import DEFAULT_VEHICLE, HUB_ENDPOINT

log = logging.getLogger(__name__)

LOOPBACK_LISTEN = "tcp/127.0.0.1:0"
Mode = Literal["peer", "client", "router"]


@dataclass
class BusOptions:
    mode: Mode = "peer"
    connect: list[str] = field(default_factory=lambda: [HUB_ENDPOINT])
    listen: list[str] = field(default_factory=lambda: [LOOPBACK_LISTEN])
    config_file: str | None = None  # a zenoh json5 config; flags are applied on top of it
    patches: list[str] = field(default_factory=list)  # "KEY:JSON5VALUE" inserted last
    vehicle: str = DEFAULT_VEHICLE

    def zenoh_config(self) -> zenoh.Config:
        conf = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen and self.mode != "client":
            conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.mode == "peer":
            # keep retrying the hub instead of failing when it starts after us
            conf.insert_json5("connect/timeout_ms", json.dumps({"router": -1, "peer": -1, "client": -1}))
            conf.insert_json5("connect/exit_on_failure", json.dumps({"router": False, "peer": False, "client": False}))
        for patch in self.patches:
            k, sep, v = patch.partition(":")
            if not sep:
                raise ValueError(f"--cfg expects KEY:VALUE, got {patch!r}")
            conf.insert_json5(k, v)
        return conf


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh bus")
    g.add_argument("--mode", choices=["peer", "client", "router"], default=None, help="zenoh mode (default peer)")
    g.add_argument("--connect", "-e", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to connect to, repeatable (default {HUB_ENDPOINT})")
    g.add_argument("--listen", "-l", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to listen on, repeatable (default {LOOPBACK_LISTEN})")
    g.add_argument("--zenoh-config", default=None, metavar="FILE", help="zenoh json5 config file")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE", help="zenoh config patch, repeatable")
    g.add_argument("--vehicle", default=None, help=f"vehicle name in the key expressions (default {DEFAULT_VEHICLE})")


def _env_list(name: str) -> list[str] | None:
    raw = os.environ.get(name)
    return [p.strip() for p in raw.split(",") if p.strip()] if raw else None


def options_from_args(args: argparse.Namespace | None = None) -> BusOptions:
    """Flags over environment over defaults."""
    opts = BusOptions()
    env_mode = os.environ.get("LOSTCARGO_MODE")
    opts.mode = getattr(args, "mode", None) or env_mode or opts.mode  # type: ignore[assignment]
    opts.connect = getattr(args, "connect", None) or _env_list("LOSTCARGO_CONNECT") or opts.connect
    opts.listen = getattr(args, "listen", None) or _env_list("LOSTCARGO_LISTEN") or opts.listen
    opts.config_file = getattr(args, "zenoh_config", None) or os.environ.get("LOSTCARGO_ZENOH_CONFIG")
    opts.patches = list(getattr(args, "cfg", None) or [])
    opts.vehicle = getattr(args, "vehicle", None) or os.environ.get("LOSTCARGO_VEHICLE") or opts.vehicle
    if opts.mode not in ("peer", "client", "router"):
        raise ValueError(f"zenoh mode must be peer, client or router, got {opts.mode!r}")
    return opts


_log_ready = False


def open_session(opts: BusOptions) -> zenoh.Session:
    """Open a zenoh session; the caller must ``close()`` it (zenoh-python can hang at exit otherwise)."""
    global _log_ready
    if not _log_ready:
        zenoh.init_log_from_env_or("error")
        _log_ready = True
    log.debug("opening zenoh %s session connect=%s listen=%s", opts.mode, opts.connect, opts.listen)
    return zenoh.open(opts.zenoh_config())
