"""`lostcargo router`: a zenoh session in router mode, the hub the other processes connect to.

zenohd is not on PyPI; this embedded router does the same job for a deployment (the official
``zenohd`` or the ``eclipse/zenoh`` image can replace it: same endpoints, same json5 config).
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading

from services.common.bus import HUB_ENDPOINT, BusOptions, open_session

log = logging.getLogger("lostcargo.router")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", "-l", action="append", default=None, metavar="ENDPOINT",
                        help=f"endpoint to listen on, repeatable (default {HUB_ENDPOINT})")
    parser.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                        help="other routers to connect to, repeatable")
    parser.add_argument("--zenoh-config", default=None, metavar="FILE", help="zenoh json5 config file")
    parser.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE", help="zenoh config patch")


def run(args: argparse.Namespace) -> int:
    opts = BusOptions(mode="router", connect=args.connect, listen=args.listen or [HUB_ENDPOINT],
                      config_file=args.zenoh_config, patches=args.cfg)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = open_session(opts)
    try:
        log.info("zenoh router %s listening on %s", session.zid(), ", ".join(opts.listen))
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0
