"""Training loop of the UON network (torch): class-weighted cross entropy on augmented crops.

:func:`fit` trains on in-memory frames and validates once per epoch (per-class IoU,
obstacle-vs-free-space AP, object-level detections of UON stixels); :func:`train` adds loading,
checkpoints (``last.pt`` every epoch, ``best.pt`` by validation AP), ``resume`` and the ONNX export.
The learning rate follows a warm-up and a cosine decay over the planned steps, or over the time
budget when ``max_minutes`` is set and would end first, so a time-capped run still anneals.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import pathlib
import random
import shutil
import time

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from services.common.geometry import LAF_CAMERA_2048
from services.eval.metric import ignore_band_px
from services.uon.config import PAPER_STIXELS
from services.uon.data import Augment, CropSampler, Frame, load_frames
from services.uon.decals import DecalOptions
from services.uon.evaluate import UonTally
from services.uon.labels import OBSTACLE, labels_from_classes
from services.uon.nets import WithSoftmax, build
from services.uon.stixels import argmax3, uon_stixels

log = logging.getLogger(__name__)


@dataclasses.dataclass
class TrainOptions:
    data: str = "data/synth"
    out: str = "models/uon.onnx"
    arch: str = "fast"
    width: float | None = None  # channel width (None = the architecture's default)
    epochs: int = 20
    steps_per_epoch: int = 250
    batch_size: int = 8
    crop_h: int = 192
    crop_w: int = 384
    image_width: int = 1024  # frames are resized to this width before cropping
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    obstacle_weight: float = 4.0
    p_obstacle: float = 0.6
    scale_min: float = 0.7
    scale_max: float = 1.4
    decals: float = 0.0  # mean road markings painted per crop as free space (hard negatives); 0: none
    select_on: str | None = None  # held-out folders (DIR or DIR:SPLIT, comma separated) that pick the epoch exported
    val_every: int = 10  # every val_every-th frame of the train split is held out for validation
    stixel_width: int = 8  # of the validation's stixels: PAPER_STIXELS (train_command reads literals here)
    seed: int = 0
    threads: int = 2
    device: str = "auto"  # auto = cuda when present, else cpu
    checkpoints: str = "data/checkpoints"
    resume: bool | str = False  # True: CHECKPOINTS/last.pt; a path: that checkpoint (e.g. models/uon.pt)
    max_minutes: float | None = None
    limit_frames: int | None = None
    progress: bool = True


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def split_train_val(frames: list[Frame], every: int) -> tuple[list[Frame], list[Frame]]:
    """Every ``every``-th frame is validation; a single frame is used for both."""
    if len(frames) < 2 or every < 2:
        return frames, frames[:1]
    val = [f for i, f in enumerate(frames) if i % every == every - 1]
    train = [f for i, f in enumerate(frames) if i % every != every - 1]
    return train, val


def class_weights(obstacle_weight: float) -> torch.Tensor:
    w = torch.ones(3)
    w[OBSTACLE] = obstacle_weight
    return w


@torch.no_grad()
def validate(net: torch.nn.Module, frames: list[Frame], device: torch.device,
             stixel_width: int = PAPER_STIXELS["stixel_width"], progress: bool = False) -> dict[str, float]:
    """Pixel and object metrics of ``net`` on full ``frames`` (the deployed softmax path)."""
    was = net.training
    net.eval()
    model = WithSoftmax(net)
    tally = UonTally()
    for f in tqdm(frames, desc="validate", unit="frame", disable=not progress, leave=False):
        x = torch.from_numpy(f.image.transpose(2, 0, 1)[None].astype(np.float32)).to(device)
        probs = model(x)[0].cpu().numpy()
        cols = uon_stixels(argmax3(probs), None, None, stixel_width, probs)
        # frames carry no camera: the ignore band of the Lost and Found rig at the frame's width
        band = ignore_band_px(LAF_CAMERA_2048.scaled(f.classes.shape[1]).fx)
        tally.add(probs, labels_from_classes(f.classes), f.instances, band, cols)
    net.train(was)
    return tally.summary()


def _lr_factor(step: int, total_steps: int, elapsed_s: float, budget_s: float | None, warmup: int) -> tuple[float, float]:
    progress = step / max(1, total_steps)
    if budget_s:
        progress = max(progress, elapsed_s / budget_s)
    warm = min(1.0, (step + 1) / max(1, warmup))
    return warm * 0.5 * (1 + math.cos(math.pi * min(1.0, progress))), progress


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def _restore(net, optim, state: dict | None) -> dict:
    """The run's state with every counter present; the network and optimiser restored from it."""
    state = dict(state or {})
    if "model" in state:
        net.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
    for key, value in (("epoch", 0), ("step", 0), ("elapsed_s", 0.0), ("history", []), ("best_score", -math.inf)):
        state.setdefault(key, value)
    return state


def _train_epoch(net, optim, sampler: CropSampler, weights, device, opts: TrainOptions, state: dict,
                 total_steps: int, budget_s: float | None) -> tuple[list[float], float]:
    """One epoch of steps (fewer when the step or time budget runs out): its losses and the
    schedule's progress (1.0 = the run is over)."""
    losses: list[float] = []
    progress = 0.0
    t_epoch = time.monotonic()
    bar = tqdm(range(opts.steps_per_epoch), desc=f"epoch {state['epoch'] + 1}/{opts.epochs}", unit="step",
               disable=not opts.progress)
    for _ in bar:
        factor, progress = _lr_factor(state["step"], total_steps,
                                      state["elapsed_s"] + time.monotonic() - t_epoch, budget_s, opts.warmup_steps)
        if progress >= 1.0:
            break
        for g in optim.param_groups:
            g["lr"] = opts.lr * factor
        x, y = sampler.batch(opts.batch_size)
        x, y = torch.from_numpy(x).to(device), torch.from_numpy(y).to(device)
        loss = F.cross_entropy(net(x), y, weight=weights)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        losses.append(float(loss.detach()))
        state["step"] += 1
        bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}", lr=f"{opts.lr * factor:.1e}")
    state["elapsed_s"] += time.monotonic() - t_epoch
    return losses, progress


def _close_epoch(net, optim, state: dict, losses: list[float], metrics: dict) -> None:
    """Record the epoch's figures in the state and whether its validation score is the best so far."""
    entry = {"epoch": state["epoch"] + 1, "steps": state["step"],
             "train_loss": float(np.mean(losses)) if losses else float("nan"),
             "elapsed_min": round(state["elapsed_s"] / 60, 2), **metrics}
    state["history"].append(entry)
    log.info("epoch %d: %s", entry["epoch"], json.dumps({k: round(v, 4) if isinstance(v, float) else v
                                                          for k, v in entry.items()}))
    score = metrics.get("ap_obstacle_vs_free", float("nan"))
    if not np.isfinite(score):
        score = -entry["train_loss"]
    state["improved"] = bool(score > state["best_score"])
    if state["improved"]:
        state["best_score"] = float(score)
    state["epoch"] = entry["epoch"]
    state["model"] = net.state_dict()
    state["optim"] = optim.state_dict()


def fit(train_frames: list[Frame], val_frames: list[Frame], opts: TrainOptions,
        state: dict | None = None, on_epoch=None) -> tuple[torch.nn.Module, dict]:
    """Train a fresh (or ``state``-restored) network; returns it and the run's state.

    ``on_epoch(net, state)`` is called after each epoch's validation (checkpointing).
    The returned state holds ``history``: one dict per epoch with the mean training loss and the
    validation metrics.
    """
    _seed_all(opts.seed)
    torch.set_num_threads(max(1, opts.threads))
    device = pick_device(opts.device)
    net = build(opts.arch, opts.width).to(device)
    optim = torch.optim.AdamW([p for p in net.parameters() if p.requires_grad], lr=opts.lr,
                              weight_decay=opts.weight_decay)
    state = _restore(net, optim, state)
    weights = class_weights(opts.obstacle_weight).to(device)
    aug = Augment(scale_min=opts.scale_min, scale_max=opts.scale_max, p_obstacle=opts.p_obstacle,
                  decals=DecalOptions(per_crop=opts.decals) if opts.decals > 0 else None)
    total_steps = opts.epochs * opts.steps_per_epoch
    budget_s = opts.max_minutes * 60 if opts.max_minutes else None
    progress = 0.0
    while state["epoch"] < opts.epochs and progress < 1.0:
        # one sampler per epoch, seeded by epoch: a resumed run draws the same crops
        sampler = CropSampler(train_frames, (opts.crop_h, opts.crop_w), seed=opts.seed * 100003 + state["epoch"],
                              aug=aug)
        net.train()
        losses, progress = _train_epoch(net, optim, sampler, weights, device, opts, state, total_steps, budget_s)
        metrics = validate(net, val_frames, device, opts.stixel_width, opts.progress) if val_frames else {}
        _close_epoch(net, optim, state, losses, metrics)
        if on_epoch is not None:
            on_epoch(net, state)
    return net, state


def train(opts: TrainOptions) -> dict:
    """Load the data, train with checkpoints, export the best model to ``opts.out``; a summary dict."""
    select_sets = selection_sets(opts.select_on)  # refused before anything is loaded
    ckpt_dir = pathlib.Path(opts.checkpoints)
    state = None
    last = ckpt_dir / "last.pt"
    if opts.resume:
        src = last if opts.resume is True else pathlib.Path(opts.resume)
        if not src.exists():
            raise FileNotFoundError(f"--resume given but {src} does not exist")
        state = torch.load(src, map_location="cpu", weights_only=False)
        _require_same_network(state.get("options", {}), f"checkpoint {src}", dataclasses.asdict(opts), "options say")
        log.info("resuming from %s at epoch %d, step %d", src, state["epoch"], state["step"])
        # --epochs counts from the first run (cumulative); a --max-minutes budget is this run's own
        state["elapsed_s"] = 0.0
        state["runs"] = state.get("runs", []) + [{"from_step": state["step"], "data": opts.data}]
    train_frames, val_frames = [], []
    for root in str(opts.data).split(","):  # several folders: each split into train and validation frames
        frames = load_frames(root, "train", opts.image_width, opts.limit_frames, opts.progress)
        t, v = split_train_val(frames, opts.val_every)
        train_frames += t
        val_frames += with_pasted_obstacles(v, seed=opts.seed)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    log.info("%d training frames, %d validation frames (held out of the train split)", len(train_frames), len(val_frames))

    def on_epoch(net: torch.nn.Module, st: dict) -> None:
        st["options"] = dataclasses.asdict(opts)
        if select_sets:
            _score_for_selection(net, st, select_sets, ckpt_dir, opts.threads)
        torch.save(st, ckpt_dir / "last.tmp")
        (ckpt_dir / "last.tmp").replace(last)
        if st.get("improved"):
            _save_epoch(st, st["history"][-1], ckpt_dir / "best.pt")
        (ckpt_dir / "history.json").write_text(json.dumps(st["history"], indent=1))

    _, state = fit(train_frames, val_frames, opts, state, on_epoch)
    # a resumed run keeps the earlier runs' best score: when no epoch of this run beats it there is no
    # best.pt in this run's folder, and the last checkpoint is exported instead; with --select-on the
    # epoch the held-out folders picked is exported
    best = ckpt_dir / ("selected.pt" if select_sets else "best.pt")
    summary = export_checkpoint(best if best.exists() else last, opts.out)
    # the small training checkpoint beside the ONNX file: `lostcargo train --resume models/uon.pt` goes on
    beside = pathlib.Path(opts.out).with_suffix(".pt")
    shutil.copyfile(last, beside)
    summary["checkpoint"] = str(beside)
    summary["cumulative_steps"] = state["step"]
    return summary


def _require_same_network(a: dict, a_name: str, b: dict, b_name: str) -> None:
    """Two checkpoints' (or a checkpoint's and the options') networks must be one architecture and width."""
    for key in ("arch", "width"):
        if a.get(key) != b.get(key):
            raise ValueError(f"{a_name} has {key}={a.get(key)!r}, {b_name} {b.get(key)!r}")


def _save_epoch(state: dict, metrics: dict, path: pathlib.Path) -> None:
    """One epoch's network as a small checkpoint (best.pt, selected.pt): what export_checkpoint reads."""
    torch.save({"model": state["model"], "options": state["options"], "epoch": state["epoch"], "metrics": metrics}, path)


def selection_sets(select_on: str | None) -> list[tuple[str, str]]:
    """(folder, split) pairs that pick the exported epoch; a test split is refused (never tuned on)."""
    if not select_on:
        return []
    from services.uon.evaluate import held_out_sets

    return held_out_sets([x for x in str(select_on).split(",") if x], "--select-on")


def _score_for_selection(net: torch.nn.Module, state: dict, sets: list[tuple[str, str]], ckpt_dir: pathlib.Path,
                         threads: int) -> None:
    """The epoch's pooled pixel AP on the held-out ``sets`` through the service's path (ONNX, its
    view and stixel settings), into the epoch's history entry; the best epoch so far is kept as
    ``selected.pt``."""
    import copy

    from services.uon.evaluate import evaluate, service_settings
    from services.uon.export import export_onnx

    names = [f"{root}:{split}" for root, split in sets]
    path = export_onnx(copy.deepcopy(net), ckpt_dir / "epoch.onnx")
    res = evaluate(str(path), names, threads=max(1, threads), progress=False, **service_settings())
    entry = state["history"][-1]
    entry["select_ap"], entry["select_fpr_at_95_tpr"] = res["ap_obstacle_vs_free"], res["fpr_at_95_tpr"]
    log.info("epoch %d on the selection sets: pixel AP %.4f", entry["epoch"], entry["select_ap"])
    best = state.get("select_best") or {}
    if best.get("sets") != names:  # scores on other folders (an earlier run's) do not compare
        best = {"sets": names, "ap": -math.inf}
    if np.isfinite(entry["select_ap"]) and entry["select_ap"] > best["ap"]:
        best = {"sets": names, "ap": float(entry["select_ap"]), "epoch": state["epoch"]}
        _save_epoch(state, entry, ckpt_dir / "selected.pt")
    state["select_best"] = best


def with_pasted_obstacles(frames: list[Frame], seed: int = 0, per_frame: float = 4.0) -> list[Frame]:
    """Validation copies of ``frames`` with a fixed set of pasted obstacles (same every epoch and run),
    so frames without obstacles of their own (real road images) still measure obstacle AP."""
    from services.uon.composite import PasteOptions, paste_obstacles

    rng = np.random.default_rng([seed, 7])
    out = []
    for f in frames:
        if f.camera is None:
            out.append(f)
            continue
        img, cls, inst = f.image.astype(np.float32), f.classes.copy(), f.instances.copy()
        depth, cam = f.depth(0, cls.shape[0], 0, cls.shape[1])
        paste_obstacles(rng, img, cls, inst, depth, cam, PasteOptions(per_crop=per_frame))
        out.append(Frame(np.clip(img + 0.5, 0, 255).astype(np.uint8), cls, inst, f.name + "+pasted", f.camera,
                         f.disparity))
    return out


def blend_weights(base: dict, tuned: dict, alpha: float) -> dict:
    """(1 − alpha)·base + alpha·tuned for every floating-point tensor of two state dicts of one
    architecture (batch-norm statistics included; integer counters are the tuned model's).

    A network between one that generalises and the same network trained further can keep much of
    both (models/MODEL_CARD.md, Run 10).
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"blend alpha must lie in [0, 1], got {alpha}")
    if base.keys() != tuned.keys() or any(base[k].shape != tuned[k].shape for k in tuned):
        raise ValueError("the two checkpoints hold different networks: blend needs one architecture and width")
    return {k: ((1 - alpha) * base[k].double() + alpha * v.double()).to(v.dtype) if v.is_floating_point() else v
            for k, v in tuned.items()}


def export_checkpoint(ckpt_path: str | pathlib.Path, out: str | pathlib.Path,
                      blend_from: str | pathlib.Path | None = None, blend_alpha: float = 1.0) -> dict:
    """Export a ``best.pt``-style checkpoint to ONNX (softmax inside) and check parity.

    ``blend_from``: export (1 − ``blend_alpha``)·that checkpoint + ``blend_alpha``·this one instead
    (:func:`blend_weights`).
    """
    from services.uon.export import export_onnx, parity

    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    o = ckpt["options"]
    net = build(o["arch"], o["width"])
    state = ckpt["model"]
    if blend_from is not None:
        base = torch.load(blend_from, map_location="cpu", weights_only=False)
        _require_same_network(base["options"], str(blend_from), o, str(ckpt_path))
        state = blend_weights(base["model"], state, blend_alpha)
    net.load_state_dict(state)
    net.eval()
    # best.pt or last.pt; a blend has no validation figures of its own
    metrics = {} if blend_from is not None else ckpt.get("metrics") or (ckpt.get("history") or [{}])[-1]
    meta = {"arch": o["arch"], "width": o["width"], "epoch": ckpt.get("epoch"), "crop": [o["crop_h"], o["crop_w"]],
            "image_width": o["image_width"], "obstacle_weight": o["obstacle_weight"],
            "validation": {k: v for k, v in metrics.items() if isinstance(v, (int, float))}}
    if blend_from is not None:
        meta["blend"] = {"from": str(blend_from), "alpha": blend_alpha}
    path = export_onnx(net, out, metadata=meta)
    diff = parity(net, path)
    if diff > 1e-4:
        raise RuntimeError(f"exported {path} disagrees with torch by {diff:.2e} (> 1e-4)")
    summary = {"onnx": str(path), "bytes": path.stat().st_size, "parity_max_abs": diff, "epoch": ckpt.get("epoch"),
               "validation": metrics}
    log.info("exported %s (%.1f kB, parity %.1e)", path, path.stat().st_size / 1e3, diff)
    return summary


__all__ = ["TrainOptions", "fit", "train", "validate", "export_checkpoint", "blend_weights", "split_train_val"]
