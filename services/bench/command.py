"""`lostcargo bench [SECTION ...]`: one JSON document of timings, medians over repetitions.

Each section is a function returning ``{figure_with_unit: value, ...}``; a section that cannot
measure on this machine returns ``{"skipped": reason}`` instead of inventing figures.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import os
import platform
import sys
import time

# section -> "module:function"
SECTIONS: dict[str, str] = {
    "bus": "services.bench.bus:bench_bus",
    "stereo": "services.stereo.bench:bench_stereo",
    "fpht": "services.fpht.bench:bench_fpht",
    "uon": "services.uon.bench:bench_uon",
    "fusion": "services.fusion.bench:bench_fusion",
    "stixels": "services.stixels.bench:bench_stixels",
    "pipeline": "services.up.bench:bench_pipeline",
    "gateway": "services.bench.gateway:bench_gateway",
    "network": "services.deploy.bench:bench_network",
    "synth": "services.camera.bench:bench_synth",
    "record": "services.record.bench:bench_record",
}


# flags handed to every section whose function takes a parameter of that name
SECTION_OPTIONS = ("width", "height", "source", "window_s", "repeats", "rate_hz", "sets")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sections", nargs="*", metavar="SECTION", help=f"any of {', '.join(SECTIONS)} (default all)")
    parser.add_argument("--out", default=None, help="also write the JSON to this file")
    parser.add_argument("--width", type=int, default=None, help="input width, px (sections that take one, e.g. pipeline)")
    parser.add_argument("--height", type=int, default=None, help="input height, px (default width/2 where it applies)")
    parser.add_argument("--source", default=None, help="camera source of the pipeline section: synth or laf:DIR[:split]")
    parser.add_argument("--window-s", type=float, default=None, help="measurement window, s (pipeline, gateway)")
    parser.add_argument("--repeats", type=int, default=None, help="repetitions (sections that take them)")
    parser.add_argument("--rate", dest="rate_hz", type=float, default=None,
                        help="camera frames per second (pipeline, gateway; default the camera's 10)")
    parser.add_argument("--set", dest="sets", action="append", default=None, metavar="SERVICE.FIELD=JSON",
                        help="a config override of the system the pipeline section starts (as `lostcargo up --set`)")


def machine() -> dict:
    info = {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        info["load_avg_1m"] = os.getloadavg()[0]
    except OSError:
        pass
    return info


def section_kwargs(fn, options: dict) -> dict:
    """The given options (None = not given) that ``fn`` takes as parameters."""
    params = inspect.signature(fn).parameters
    kw = {k: v for k, v in options.items() if v is not None and k in params}
    if "sets" in kw:
        kw["sets"] = tuple(kw["sets"])
    if "width" in kw and "height" in params and "height" not in kw:
        kw["height"] = kw["width"] // 2  # the rig's aspect ratio
    return kw


def run_section(name: str, options: dict | None = None) -> dict:
    module, _, func = SECTIONS[name].partition(":")
    fn = getattr(importlib.import_module(module), func)
    t0 = time.perf_counter()
    result = fn(**section_kwargs(fn, options or {}))
    result["section_wall_s"] = round(time.perf_counter() - t0, 2)
    return result


def run(args: argparse.Namespace) -> int:
    unknown = [s for s in args.sections if s not in SECTIONS]
    if unknown:
        print(f"unknown bench sections {unknown}; known: {list(SECTIONS)}", file=sys.stderr)
        return 2
    doc: dict = {}
    for name in args.sections or list(SECTIONS):
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        doc[name] = run_section(name, {k: getattr(args, k) for k in SECTION_OPTIONS})
    doc["machine"] = machine()
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0
