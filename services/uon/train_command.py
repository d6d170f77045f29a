"""`lostcargo train`: train the UON network on a rendered train split and export it to ONNX.

Example (the shipped model's recipe is in models/MODEL_CARD.md):
    lostcargo train --data data/synth --out models/uon.onnx --epochs 20
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys



def _defaults():
    # TrainOptions lives beside torch code; read its defaults without importing torch
    import ast
    import pathlib

    src = (pathlib.Path(__file__).parent / "train.py").read_text()
    tree = ast.parse(src)
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name == "TrainOptions":
            out = {}
            for item in node.body:
                if isinstance(item, ast.AnnAssign) and item.value is not None:
                    out[item.target.id] = ast.literal_eval(item.value)
            return out
    raise RuntimeError("TrainOptions not found in services/uon/train.py")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = _defaults()
    a = parser.add_argument
    a("--data", required=True, nargs="+", help="Lost and Found style folders holding a train split (rendered training styles A and C, "
      "imported real frames; never a test split or a held-out style)")
    a("--out", default=d["out"], help=f"ONNX file to write (default {d['out']})")
    a("--arch", default=d["arch"], choices=("fast", "googlenet"),
      help="fast: CPU encoder-decoder (default); googlenet: the paper's FCN-GoogLeNet")
    a("--width", type=float, default=None, help="channel width (fast: channels at 1/2 res, default 16; googlenet: multiplier, default 1.0)")
    a("--epochs", type=int, default=d["epochs"])
    a("--steps-per-epoch", type=int, default=d["steps_per_epoch"])
    a("--batch-size", type=int, default=d["batch_size"])
    a("--crop", type=int, nargs=2, default=[d["crop_h"], d["crop_w"]], metavar=("H", "W"), help="crop size in px")
    a("--image-width", type=int, default=d["image_width"], help="wider frames are downscaled to this width first")
    a("--lr", type=float, default=d["lr"])
    a("--weight-decay", type=float, default=d["weight_decay"])
    a("--obstacle-weight", type=float, default=d["obstacle_weight"], help="cross-entropy weight of the obstacle class")
    a("--p-obstacle", type=float, default=d["p_obstacle"], help="share of crops centred on an obstacle")
    a("--decals", type=float, default=d["decals"],
      help="mean road markings painted per crop as free space (hard negatives; services/uon/decals.py); 0: none")
    a("--scale", type=float, nargs=2, default=[d["scale_min"], d["scale_max"]], metavar=("MIN", "MAX"))
    a("--select-on", nargs="+", default=None, metavar="DIR[:SPLIT]",
      help="held-out folders (split val unless named; never a test split) whose pooled pixel AP, through the "
           "service's path, picks the epoch exported (e.g. the held-out style's val sets)")
    a("--val-every", type=int, default=d["val_every"], help="every N-th train frame is held out for validation")
    a("--seed", type=int, default=d["seed"])
    a("--threads", type=int, default=d["threads"], help="torch CPU threads")
    a("--device", default=d["device"], help="auto (cuda when present), cpu or cuda")
    a("--checkpoints", default=d["checkpoints"], help="folder for last.pt, best.pt and history.json")
    a("--resume", nargs="?", const=True, default=False, metavar="CKPT",
      help="continue training: from CKPT (e.g. models/uon.pt, written beside --out) or CHECKPOINTS/last.pt")
    a("--max-minutes", type=float, default=None, help="wall-time budget; the learning rate anneals to fit it")
    a("--limit-frames", type=int, default=None, help="use only the first N frames")
    a("--export-only", metavar="CKPT", default=None, help="skip training; export this checkpoint to --out")
    a("--blend-from", metavar="CKPT", default=None,
      help="with --export-only: export (1 - ALPHA) x this checkpoint + ALPHA x the exported one (same network)")
    a("--blend-alpha", type=float, default=0.5, help="weight of the --export-only checkpoint in a blend (0..1)")
    a("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    from services.uon.train import TrainOptions, export_checkpoint, train

    if args.export_only:
        summary = export_checkpoint(args.export_only, args.out, args.blend_from, args.blend_alpha)
    elif args.blend_from:
        raise SystemExit("--blend-from needs --export-only (the checkpoint it is blended with)")
    else:
        opts = TrainOptions(
            data=",".join(args.data), out=args.out, arch=args.arch, width=args.width, epochs=args.epochs,
            steps_per_epoch=args.steps_per_epoch, batch_size=args.batch_size, crop_h=args.crop[0],
            crop_w=args.crop[1], image_width=args.image_width, lr=args.lr, weight_decay=args.weight_decay,
            obstacle_weight=args.obstacle_weight, p_obstacle=args.p_obstacle, scale_min=args.scale[0],
            scale_max=args.scale[1], decals=args.decals,
            select_on=",".join(args.select_on) if args.select_on else None, val_every=args.val_every, seed=args.seed, threads=args.threads,
            device=args.device, checkpoints=args.checkpoints, resume=args.resume, max_minutes=args.max_minutes,
            limit_frames=args.limit_frames, progress=not args.no_progress,
        )
        summary = train(opts)
        summary["options"] = dataclasses.asdict(opts)
    json.dump(summary, sys.stdout, indent=1, default=str)
    print()
    return 0
