"""Temperature scaling of UON's softmax on held-out frames, and its calibration error.

Fusion multiplies p(obstacle) with the geometric channel's probability, so the number must mean
what it says. One temperature T (softmax(log p / T)) is fitted by minimising the negative
log-likelihood of the labelled pixels of held-out frames (the validation frames training never
learns from: every ``--val-every``-th frame of each training folder, with the same fixed pasted
obstacles training validates on). The expected calibration error (ECE, 15 equal-width bins of the
top-class confidence) is reported before and after.

    python -m services.uon.calibrate --model models/uon.onnx --data data/synth data/camvid
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from services.uon.pipeline import calibrate

ECE_BINS = 15


def _sample(probs: np.ndarray, classes: np.ndarray, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A class-balanced pixel sample: all obstacle pixels (rare) plus ``n`` random others."""
    flat_p = probs.reshape(3, -1).T
    flat_c = classes.ravel()
    obst = np.flatnonzero(flat_c == 1)
    other = rng.choice(np.flatnonzero(flat_c != 1), size=min(n, int((flat_c != 1).sum())), replace=False)
    idx = np.concatenate([obst, other])
    return flat_p[idx], flat_c[idx]


def nll(p: np.ndarray, y: np.ndarray, t: float) -> float:
    q = calibrate(p.T[:, :, None], t)[:, :, 0].T
    return float(-np.mean(np.log(np.maximum(q[np.arange(len(y)), y], 1e-7))))


def fit_temperature(p: np.ndarray, y: np.ndarray, lo: float = 0.25, hi: float = 8.0) -> float:
    """T minimising the NLL of labels ``y`` (N,) under probabilities ``p`` (N, 3): golden section on log T."""
    a, b = np.log(lo), np.log(hi)
    g = (np.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = nll(p, y, np.exp(c)), nll(p, y, np.exp(d))
    for _ in range(40):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = nll(p, y, np.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = nll(p, y, np.exp(d))
    return float(np.exp((a + b) / 2))


def ece(p: np.ndarray, y: np.ndarray, bins: int = ECE_BINS) -> float:
    """Expected calibration error of the top-class confidence (fraction, 0 = calibrated)."""
    conf = p.max(axis=1)
    right = p.argmax(axis=1) == y
    edges = np.linspace(0, 1, bins + 1)
    k = np.clip(np.digitize(conf, edges) - 1, 0, bins - 1)
    total = 0.0
    for b in range(bins):
        m = k == b
        if m.any():
            total += m.mean() * abs(conf[m].mean() - right[m].mean())
    return float(total)


def held_out_pixels(model_path: str, data: list[str], val_every: int, seed: int, image_width: int,
                    per_frame: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) probabilities and (N,) classes from the held-out frames of every training folder."""
    from services.uon.data import load_frames
    from services.uon.inference import UonModel
    from services.uon.train import split_train_val, with_pasted_obstacles

    model = UonModel(model_path, threads=(1, 1))
    rng = np.random.default_rng(seed)
    ps, ys = [], []
    for root in data:
        _, val = split_train_val(load_frames(root, "train", image_width, progress=False), val_every)
        for f in with_pasted_obstacles(val, seed=seed):
            probs = model.predict(f.image)
            p, y = _sample(probs, f.classes, rng, per_frame)
            ps.append(p)
            ys.append(y)
    return np.concatenate(ps), np.concatenate(ys).astype(np.int64)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", nargs="+", required=True, help="the training folders (their held-out frames are used)")
    ap.add_argument("--val-every", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0, help="training's --seed (the same pasted validation obstacles)")
    ap.add_argument("--image-width", type=int, default=1024)
    a = ap.parse_args(argv)
    p, y = held_out_pixels(a.model, a.data, a.val_every, a.seed, a.image_width)
    t = fit_temperature(p, y)
    q = calibrate(p.T[:, :, None], t)[:, :, 0].T
    out = {"pixels": int(len(y)), "temperature": round(t, 4), "nll_before": round(nll(p, y, 1.0), 4),
           "nll_after": round(nll(p, y, t), 4), "ece_before": round(ece(p, y), 4), "ece_after": round(ece(q, y), 4)}
    json.dump(out, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
