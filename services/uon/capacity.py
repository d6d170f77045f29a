"""UON networks side by side: held-out pixel AP beside the CPU time of one frame (issue: capacity
chosen by out-of-style AP per CPU millisecond).

    python -m services.uon.capacity --model data/cap8/uon.onnx --model models/uon.onnx \\
        --group B=data/valB2048,data/valB2048b,data/valB2048c \\
        --group A=data/tune2048:train,data/tune2048b:train,data/valA2048 [--repeats 15] [--out cap.json]

For every model and every group of held-out folders (split val unless named; a test split is
refused) the pooled obstacle-vs-free-space pixel AP and FPR at 95 % TPR through the uon service's
view and stixel settings (:func:`services.uon.evaluate.evaluate` with
:func:`~services.uon.evaluate.service_settings`), the network's parameters (from the ONNX weights)
and the median wall and process CPU time of the service's heat map
(:func:`services.uon.pipeline.heatmap_probs`) on one thread, on the first frame of the first
group, all models timed in turns so that the machine's load falls on each alike.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

import numpy as np

from services.common.groups import parse_group


def parameters(path: str | Path) -> int:
    """Number of weights in an ONNX model's initialisers: what inference computes with (batch norms
    folded into their convolutions by the export, so a little under the training network's count)."""
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(path), load_external_data=False)
    return int(sum(numpy_helper.to_array(t).size for t in model.graph.initializer))


def time_models(paths: list[str], left: np.ndarray, camera, repeats: int) -> dict[str, dict[str, float]]:
    """Median wall and CPU ms of the service's heat map per model, one thread, models in turns."""
    from services.uon.bench import interleaved_wall_cpu_ms
    from services.uon.config import UonConfig
    from services.uon.inference import load_checked
    from services.uon.pipeline import heatmap_probs

    cfg = UonConfig(intra_op_threads=1, inter_op_threads=1)
    models = {p: load_checked(p, cfg.providers, (1, 1), cfg.input_width) for p in paths}
    fns = {p: functools.partial(heatmap_probs, model, left, camera, cfg) for p, model in models.items()}
    return {p: {"wall_ms": round(wall, 2), "cpu_ms": round(cpu, 2)}
            for p, (wall, cpu) in interleaved_wall_cpu_ms(fns, repeats).items()}


def compare(paths: list[str], groups: dict[str, list[str]], repeats: int = 15, progress: bool = True,
            time_on: str | None = None) -> dict:
    """Every model's figures per group and its time (see the module's docstring); ``time_on``
    (DIR[:SPLIT]) names the frame timed when it is not the first group's, and with no group the
    models are only timed."""
    from services.camera.laf import LafDataset
    from services.common.runtime import pin_threads
    from services.uon.evaluate import data_sets, evaluate, held_out_sets, service_settings

    if not paths or not (groups or time_on):
        raise ValueError("at least one model and a group (or a folder to time on) are needed")
    for p in paths:
        if not Path(p).is_file():
            raise ValueError(f"{p}: no such model file")
    for items in [*groups.values(), *([[time_on]] if time_on else [])]:
        for root, _ in held_out_sets(items, "capacity"):
            if not Path(root).is_dir():
                raise ValueError(f"{root}: no such folder")
    pin_threads(1)
    settings = service_settings()
    rows = []
    for p in paths:
        row: dict = {"model": p, "parameters": parameters(p)}
        for name, items in groups.items():
            res = evaluate(p, items, "val", threads=1, progress=progress, **settings)
            row[name] = {"pixel_ap": round(res["ap_obstacle_vs_free"], 4), "fpr_at_95_tpr": round(res["fpr_at_95_tpr"], 4),
                         "frames": res["frames"]}
        rows.append(row)
    root, split = data_sets([time_on] if time_on else next(iter(groups.values())), "val")[0]
    ds = LafDataset(root, split)
    frame = ds.load(ds.frames()[0])
    times = time_models(paths, frame.left, frame.camera, repeats)
    for row in rows:
        row.update(times[row["model"]])
        for name in groups:
            row[name]["ap_per_cpu_ms"] = round(row[name]["pixel_ap"] / max(row["cpu_ms"], 1e-6), 5)
    return {"view": settings["view"], "timed_on": f"{root}:{split} {frame.left.shape[1]}x{frame.left.shape[0]}",
            "repeats": repeats, "models": rows}


def table(doc: dict) -> str:
    """The comparison as a markdown table."""
    groups = [k for k in doc["models"][0] if isinstance(doc["models"][0][k], dict)]  # none when only timed
    head = ["model", "parameters", "CPU ms", "wall ms"] + [f"{g} pixel AP %" for g in groups] + \
           [f"{g} FPR95 %" for g in groups]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in doc["models"]:
        cells = [r["model"], f"{r['parameters']:,}", f"{r['cpu_ms']:.1f}", f"{r['wall_ms']:.1f}"]
        cells += [f"{100 * r[g]['pixel_ap']:.1f}" for g in groups] + [f"{100 * r[g]['fpr_at_95_tpr']:.1f}" for g in groups]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", required=True, help="an ONNX UON model (repeatable)")
    ap.add_argument("--group", action="append", default=[], metavar="NAME=DIR[:SPLIT],...",
                    help="held-out folders pooled into one figure (repeatable)")
    ap.add_argument("--time-on", default=None, metavar="DIR[:SPLIT]",
                    help="the folder whose first frame is timed (default: the first group's first folder)")
    ap.add_argument("--repeats", type=int, default=15, help="timed heat maps per model")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    a = ap.parse_args(argv)
    try:
        groups = dict(parse_group(g, "DIR[:SPLIT]") for g in a.group)
        doc = compare(a.model, groups, a.repeats, time_on=a.time_on)
    except ValueError as exc:
        print(f"capacity: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(doc, indent=1)
    if a.out:
        Path(a.out).write_text(text)
    print(text)
    print(table(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
