"""Line charts drawn with OpenCV (no plotting library in the runtime): axes, ticks, grid, legend,
solid and dashed curves. Enough for Figs. 4-6 of the paper.

Example:
    >>> img = line_chart([Series("a", [0, 1, 2], [0.0, 0.5, 1.0])], "x", "y", title="t")
    >>> img.shape
    (480, 720, 3)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

# colour per method (BGR), stable across plots
PALETTE = {
    "fpht": (200, 110, 30), "uon": (40, 160, 40), "fusion-and": (160, 60, 160), "fusion-or": (30, 140, 230),
    "fusion-prob": (30, 30, 220), "fusion-prob-paper": (120, 40, 200), "stixels": (120, 120, 120), "semantic-stixels": (150, 150, 40),
}
_FALLBACK = [(90, 60, 20), (20, 90, 160), (100, 20, 90), (0, 120, 120)]
_FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass
class Series:
    label: str
    x: list[float]
    y: list[float | None]  # None: no value (gap)
    dashed: bool = False
    color: tuple[int, int, int] | None = None
    markers: bool = False


def _nice_ticks(lo: float, hi: float, n: int = 6) -> list[float]:
    span = max(hi - lo, 1e-12)
    raw = span / n
    mag = 10 ** np.floor(np.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    start = np.ceil(lo / step) * step
    return [float(v) for v in np.arange(start, hi + step * 1e-6, step)]


def _fmt(v: float) -> str:
    return f"{v:.0f}" if abs(v - round(v)) < 1e-9 else f"{v:.2f}".rstrip("0")


def _polyline(img, pts, color, dashed: bool, thickness: int = 2) -> None:
    if len(pts) < 2:
        if len(pts) == 1:
            cv2.circle(img, pts[0], 3, color, -1, cv2.LINE_AA)
        return
    if not dashed:
        cv2.polylines(img, [np.asarray(pts, np.int32)], False, color, thickness, cv2.LINE_AA)
        return
    # resample at 1 px along the arc, draw where the arc length falls on a dash
    p = np.asarray(pts, np.float64)
    seg = np.hypot(*np.diff(p, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, arc[-1], 1.0)
    q = np.stack([np.interp(s, arc, p[:, 0]), np.interp(s, arc, p[:, 1])], axis=1)
    on = (s % 15.0) < 9.0
    for i in np.flatnonzero(on[:-1] & on[1:]):
        cv2.line(img, tuple(int(v) for v in q[i]), tuple(int(v) for v in q[i + 1]), color, thickness, cv2.LINE_AA)


def line_chart(series: list[Series], x_label: str, y_label: str, *, title: str = "",
               x_range: tuple[float, float] | None = None, y_range: tuple[float, float] | None = None,
               size: tuple[int, int] = (720, 480), log_x: bool = False) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of the curves."""
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 70, 190, 40, 55
    xs = [x for s in series for x, y in zip(s.x, s.y) if y is not None]
    ys = [y for s in series for y in s.y if y is not None]
    tx = (lambda v: np.log10(max(v, 1e-9))) if log_x else (lambda v: v)
    x0, x1 = x_range or ((min(xs), max(xs)) if xs else (0.0, 1.0))
    y0, y1 = y_range or ((min(ys), max(ys)) if ys else (0.0, 1.0))
    if x1 <= x0:
        x1 = x0 + 1.0
    if y1 <= y0:
        y1 = y0 + 1.0
    X0, X1 = tx(x0), tx(x1)

    def px(x, y):
        u = left + (tx(x) - X0) / (X1 - X0) * (w - left - right)
        v = h - bottom - (y - y0) / (y1 - y0) * (h - top - bottom)
        return int(round(u)), int(round(v))

    # grid and ticks
    xt = ([10.0 ** k * m for k in range(int(np.floor(X0)), int(np.ceil(X1)) + 1) for m in (1, 2, 5)
           if x0 <= 10.0 ** k * m <= x1] if log_x else _nice_ticks(x0, x1))
    for v in xt:
        p = px(v, y0)
        cv2.line(img, (p[0], top), (p[0], h - bottom), (230, 230, 230), 1)
        cv2.putText(img, _fmt(v), (p[0] - 12, h - bottom + 18), _FONT, 0.42, (60, 60, 60), 1, cv2.LINE_AA)
    for v in _nice_ticks(y0, y1):
        p = px(x0, v)
        cv2.line(img, (left, p[1]), (w - right, p[1]), (230, 230, 230), 1)
        cv2.putText(img, _fmt(v), (8, p[1] + 4), _FONT, 0.42, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (w - right, h - bottom), (0, 0, 0), 1)
    cv2.putText(img, x_label, (left + (w - left - right) // 2 - 5 * len(x_label) // 2, h - 12), _FONT, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, y_label, (8, top - 12), _FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    if title:
        cv2.putText(img, title, (left + 120, 22), _FONT, 0.55, (0, 0, 0), 1, cv2.LINE_AA)

    for i, s in enumerate(series):
        color = s.color or PALETTE.get(s.label.split(" ")[0], _FALLBACK[i % len(_FALLBACK)])
        run: list[tuple[int, int]] = []
        for x, y in zip(s.x, s.y):
            if y is None or not (x0 <= x <= x1):
                _polyline(img, run, color, s.dashed)
                run = []
                continue
            run.append(px(x, min(max(y, y0), y1)))
            if s.markers:
                cv2.circle(img, run[-1], 3, color, -1, cv2.LINE_AA)
        _polyline(img, run, color, s.dashed)
        ly = top + 10 + 20 * i
        _polyline(img, [(w - right + 10, ly), (w - right + 40, ly)], color, s.dashed)
        cv2.putText(img, s.label, (w - right + 46, ly + 4), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def save(img: np.ndarray, path: str | Path) -> None:
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
