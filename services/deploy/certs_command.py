"""`lostcargo certs`: a CA and per-node certificates for a test fleet (openssl).

    lostcargo certs --out deploy/tls central=10.0.0.10 sensor gpu

writes ``ca.pem``, ``ca-key.pem`` and ``<node>.pem`` / ``<node>-key.pem``; an existing CA in
``--out`` is reused, so nodes can be added later. Copy ``ca.pem``, ``<node>.pem`` and
``<node>-key.pem`` to ``/etc/lostcargo/tls/{ca,node,node-key}.pem`` on each node.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("nodes", nargs="+", metavar="NODE[=SAN,...]",
                        help="node name (the certificate CN) and the IPs / DNS names it is dialled by")
    parser.add_argument("--out", type=Path, required=True, help="directory for the CA and the node files")
    parser.add_argument("--ca-name", default="lostcargo fleet CA", help="the CA's common name")
    parser.add_argument("--days", type=int, default=825, help="validity in days (default 825)")
    parser.add_argument("--new-ca", action="store_true", help="make a new CA even if --out holds one")


def run(args: argparse.Namespace) -> int:
    from services.deploy.certs import CertError, NodeSpec, describe, make_fleet

    try:
        nodes = [NodeSpec.parse(n) for n in args.nodes]
        fleet = make_fleet(args.out, nodes, ca_name=args.ca_name, days=args.days, reuse_ca=not args.new_ca)
    except (ValueError, CertError) as exc:
        print(f"lostcargo certs: {exc}", file=sys.stderr)
        return 2
    print(f"CA: {fleet.ca_cert}")
    for name, (cert, key) in fleet.nodes.items():
        info = describe(cert)
        print(f"{name}: {cert} {key} ({info['san']})")
    return 0
