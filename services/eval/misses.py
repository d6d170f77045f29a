"""Why each miss is missed, and where each false positive comes from (``lostcargo eval`` report).

For every ground-truth instance the judged method (Fusion-Prob) did not detect, the reason is the
first of these that holds:

* ``uon+fpht below threshold`` / ``uon below threshold`` / ``fpht below threshold``: a channel's
  stixel is a true positive on it, so the OR list held it, but its fused confidence stayed below
  ``p_thresh`` (the best confidence is kept);
* ``touched, < 50 % on it``: a channel's stixel overlaps the instance but less than the metric's
  share lies on obstacle pixels (stixels too wide or too tall for a tiny obstacle);
* ``nothing``: no channel put anything on it.

Every false positive of the method is listed with the channels that produced it and its cues.
Each entry has a crop of the left image with the channels' stixels drawn (UON blue, FPHT orange,
the method's green, the ground truth white) on a contact sheet PNG.
"""

from __future__ import annotations

import collections
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from proto.messages import CHANNEL_FPHT, CHANNEL_UON
from services.eval.metric import FrameMatch, FrameTruth, stixel_rects

CROP = (96, 160)  # rows, columns of one tile of the contact sheet
MAX_TILES = 64  # tiles per sheet (the JSON lists everything)
COLOURS = {"uon": (60, 120, 255), "fpht": (255, 150, 30), "method": (40, 220, 60), "truth": (255, 255, 255)}


@dataclass
class Miss:
    frame: str
    instance_id: int
    reason: str
    distance_m: float
    height_m: float
    height_px: int
    best_confidence: float | None  # of the candidates credited to it (None: no candidate on it)


@dataclass
class FalsePositive:
    frame: str
    channels: list[str]
    distance_m: float
    confidence: float
    p_uon: float
    p_fpht: float
    p_disp: float


def _touched(truth: FrameTruth, cols: dict, instance_id: int) -> bool:
    u0, u1, v0, v1 = stixel_rects(cols, truth.shape)
    return any(np.any(truth.instances[v0[i]:v1[i], u0[i]:u1[i]] == instance_id) for i in range(len(u0)))


def miss_reason(instance_id: int, matches: dict[str, FrameMatch], truth: FrameTruth, results: dict) -> str:
    """The first reason that holds for an instance the method did not detect (see module doc)."""
    seen = [c for c in ("uon", "fpht") if instance_id in matches[c].detected]
    if seen:
        return "+".join(seen) + " below threshold"
    if any(_touched(truth, results[c], instance_id) for c in ("uon", "fpht")):
        return "touched, < 50 % on it"
    return "nothing"


class MissSheet:
    """Collects the misses and false positives of ``method`` over an evaluation."""

    def __init__(self, method: str = "fusion-prob") -> None:
        self.method = method
        self.misses: list[Miss] = []
        self.false_positives: list[FalsePositive] = []
        self.miss_tiles: list[np.ndarray] = []
        self.fp_tiles: list[np.ndarray] = []

    def add(self, name: str, left: np.ndarray, truth: FrameTruth, objects, result,
            matches: dict[str, FrameMatch], cand_match: FrameMatch | None) -> None:
        """One frame: ``objects`` its GtObjects, ``result`` its FrameResult (label-image pixels),
        ``matches`` each method's judgement and ``cand_match`` that of the candidates (None
        without candidates), as the evaluation made them."""
        methods = result.methods
        if self.method not in matches or "uon" not in matches or "fpht" not in matches:
            return
        cand = result.candidates
        for obj in objects:
            iid = obj.instance_id
            if iid in matches[self.method].detected or iid not in truth.instance_ids():
                continue
            best = None
            if cand_match is not None and np.any(cand_match.instance == iid):
                best = float(np.max(cand["confidence"][cand_match.instance == iid]))
            self.misses.append(Miss(name, iid, miss_reason(iid, matches, truth, methods), obj.distance_m,
                                    obj.height_m, int(obj.height_px), best))
            if len(self.miss_tiles) < MAX_TILES:
                vs, us = np.nonzero(truth.instances == iid)
                self.miss_tiles.append(self._tile(left, methods, truth, (vs.mean(), us.mean()), iid))
        cols = methods[self.method]
        for i in np.flatnonzero(matches[self.method].fp):
            bits = int(cols["channels"][i])
            names = [n for bit, n in ((CHANNEL_UON, "uon"), (CHANNEL_FPHT, "fpht")) if bits & bit]
            self.false_positives.append(FalsePositive(
                name, names, float(cols["distance_m"][i]), float(cols["confidence"][i]),
                float(cols["p_uon"][i]), float(cols["p_fpht"][i]), float(cols["p_disp"][i])))
            if len(self.fp_tiles) < MAX_TILES:
                centre = (cols["v_top"][i] + cols["v_bottom"][i]) / 2, cols["u"][i] + cols["width"][i] / 2
                self.fp_tiles.append(self._tile(left, methods, truth, centre, None))

    def _tile(self, left: np.ndarray, methods: dict, truth: FrameTruth, centre, instance_id) -> np.ndarray:
        img = np.ascontiguousarray(left[..., :3] if left.ndim == 3 else np.repeat(left[..., None], 3, 2))
        if img.dtype != np.uint8:
            img = (img >> 8).astype(np.uint8)
        img = img.copy()
        for name, colour in (("uon", COLOURS["uon"]), ("fpht", COLOURS["fpht"]), (self.method, COLOURS["method"])):
            u0, u1, v0, v1 = stixel_rects(methods[name], img.shape[:2])
            for a, b, c, d in zip(u0, u1, v0, v1, strict=True):
                cv2.rectangle(img, (int(a), int(c)), (int(b) - 1, int(d) - 1), colour, 1)
        if instance_id is not None:
            vs, us = np.nonzero(truth.instances == instance_id)
            cv2.rectangle(img, (int(us.min()) - 1, int(vs.min()) - 1), (int(us.max()) + 1, int(vs.max()) + 1),
                          COLOURS["truth"], 1)
        return _crop(img, centre)

    def summary(self) -> dict:
        reasons = collections.Counter(mi.reason for mi in self.misses)
        fp_by = collections.Counter("+".join(fp.channels) or "none" for fp in self.false_positives)
        return {"method": self.method, "misses": len(self.misses), "miss_reasons": dict(reasons.most_common()),
                "false_positives": len(self.false_positives), "false_positives_by_channel": dict(fp_by.most_common())}

    def document(self) -> dict:
        return {**self.summary(), "miss_list": [asdict(mi) for mi in self.misses],
                "false_positive_list": [asdict(fp) for fp in self.false_positives]}


def _crop(img: np.ndarray, centre) -> np.ndarray:
    """A CROP-sized window around ``centre`` (row, column), twice enlarged when the image allows."""
    h, w = img.shape[:2]
    ch, cw = CROP[0] // 2, CROP[1] // 2  # half the tile in image pixels: the tile shows it 2× enlarged
    v = int(np.clip(round(centre[0]) - ch // 2, 0, max(h - ch, 0)))
    u = int(np.clip(round(centre[1]) - cw // 2, 0, max(w - cw, 0)))
    part = img[v:v + ch, u:u + cw]
    return cv2.resize(part, (CROP[1], CROP[0]), interpolation=cv2.INTER_NEAREST)


def contact_sheet(tiles: list[np.ndarray], columns: int = 8) -> np.ndarray | None:
    """Tiles in a grid (RGB uint8) or None without tiles."""
    if not tiles:
        return None
    rows = -(-len(tiles) // columns)
    sheet = np.zeros((rows * (CROP[0] + 2), columns * (CROP[1] + 2), 3), np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * (CROP[0] + 2):r * (CROP[0] + 2) + CROP[0], c * (CROP[1] + 2):c * (CROP[1] + 2) + CROP[1]] = t
    return sheet
