"""`lostcargo` command line: one sub-command per job.

Each sub-command lives in its own module exposing ``add_arguments(parser)`` and ``run(args) -> int``,
imported only when it is used (torch and onnxruntime are slow to import).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from services.common.allocator import retain_freed_memory

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("services.up.command", "run every service and the gateway on an embedded loopback bus"),
    "service": ("services.common.service_command", "run one service process"),
    "status": ("services.common.status_command", "print the status messages seen on the bus"),
    "router": ("services.common.router_command", "run a zenoh router (the hub of a deployment)"),
    "synth": ("services.camera.synth_command", "render synthetic stereo scenes in the Lost and Found layout"),
    "disparity": ("services.stereo.command", "SGM disparity of one stereo pair, Lost and Found encoding"),
    "train": ("services.uon.train_command", "train the UON network and export it to ONNX"),
    "detect": ("services.fusion.detect_command", "run the whole pipeline in-process on one stereo pair"),
    "eval": ("services.eval.command", "object-level evaluation (Table I, Figs. 4-6)"),
    "bench": ("services.bench.command", "timings as JSON (medians over repetitions)"),
    "gateway": ("services.gateway.command", "run the FastAPI gateway"),
    "record": ("services.record.record_command", "record bus traffic to an MCAP file (opens in Foxglove)"),
    "replay": ("services.record.replay_command", "publish a recording back on the bus with its frame ids"),
    "foxglove": ("services.record.foxglove_command", "serve the live bus to the Foxglove app (WebSocket)"),
    "certs": ("services.deploy.certs_command", "make a CA and per-node TLS certificates for a test fleet"),
    "heatmap": ("services.uon.heatmap_command", "UON p(obstacle) of one left image as float32 .npy (the service's code path)"),
    "quantize": ("services.uon.quantize", "int8 copy of the UON model (onnxruntime) and its float-vs-int8 figures"),
    "import-data": ("services.uon.import_data", "convert a local copy of a road dataset (CamVid) into the training layout"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lostcargo", description=__doc__.splitlines()[0])
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    # every lostcargo process starts here (the services through `service`, the gateway, eval, bench)
    retain_freed_memory()
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
