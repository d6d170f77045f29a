"""Stixel columns: the struct-of-arrays the pure detectors return and the nodes publish.

A *columns* dict maps every field of :class:`proto.messages.StixelFrame` that is per stixel
(``STIXEL_INT_FIELDS + STIXEL_FLOAT_FIELDS``) to a 1-D array of equal length. Detectors work at
processing resolution; :func:`scale_columns` brings pixel fields back to the input image.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from proto.messages import STIXEL_FLOAT_FIELDS, STIXEL_INT_FIELDS

FIELDS = STIXEL_INT_FIELDS + STIXEL_FLOAT_FIELDS
_PIXEL_FIELDS = ("u", "width", "v_top", "v_bottom")


def make_columns(n: int = 0, **values: Any) -> dict[str, np.ndarray]:
    """Columns for ``n`` stixels; fields not given are zeros.

    Example:
        >>> cols = make_columns(2, u=[0, 8], width=[8, 8])
        >>> cols["u"].tolist(), cols["confidence"].tolist()
        ([0, 8], [0.0, 0.0])
    """
    unknown = set(values) - set(FIELDS)
    if unknown:
        raise ValueError(f"unknown stixel fields {sorted(unknown)}")
    out: dict[str, np.ndarray] = {}
    for name in FIELDS:
        dtype = np.int32 if name in STIXEL_INT_FIELDS else np.float32
        arr = np.asarray(values.get(name, np.zeros(n)), dtype=dtype).reshape(-1)
        if len(arr) != n:
            raise ValueError(f"stixel field {name} has {len(arr)} entries, expected {n}")
        out[name] = arr
    return out


def count(cols: dict[str, np.ndarray]) -> int:
    return len(cols["u"])


def select(cols: dict[str, np.ndarray], mask) -> dict[str, np.ndarray]:
    """The stixels where ``mask`` (bool array or index array) holds."""
    return {k: v[mask] for k, v in cols.items()}


def firm(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The stixels a channel stands by (``tentative`` 0): FPHT's own output, what AND and OR use."""
    return select(cols, cols["tentative"] == 0)


def tentative(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """FPHT's tentative stixels (``tentative`` 1): reported only by the fusion, with UON's support."""
    return select(cols, cols["tentative"] != 0)


def concat(*parts: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    if not parts:
        return make_columns(0)
    return {k: np.concatenate([p[k] for p in parts]) for k in FIELDS}


def scale_columns(cols: dict[str, np.ndarray], sx: float) -> dict[str, np.ndarray]:
    """Pixel fields × ``sx`` (processing → input resolution); disparity scales too, metres do not.

    Columns are rounded outward so a scaled stixel covers at least the scaled area.
    """
    if sx == 1.0:
        return {k: v.copy() for k, v in cols.items()}
    out = {k: v.copy() for k, v in cols.items()}
    u0 = np.floor(cols["u"] * sx)
    u1 = np.ceil((cols["u"] + cols["width"]) * sx)
    out["u"] = u0.astype(np.int32)
    out["width"] = np.maximum(u1 - u0, 1).astype(np.int32)
    out["v_top"] = np.floor(cols["v_top"] * sx).astype(np.int32)
    # v_bottom is inclusive: the scaled stixel ends on the last row its source rows map to
    out["v_bottom"] = np.maximum(np.ceil((cols["v_bottom"].astype(np.float64) + 1) * sx) - 1,
                                 out["v_top"]).astype(np.int32)
    out["disparity"] = (cols["disparity"] * sx).astype(np.float32)
    return out


def overlap_fraction(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> np.ndarray:
    """(len a, len b) matrix: area of the intersection over the area of the smaller stixel.

    ``v_bottom`` is inclusive (the last row of the stixel), ``u + width`` exclusive.
    """
    au0, au1 = a["u"][:, None], (a["u"] + a["width"])[:, None]
    bu0, bu1 = b["u"][None, :], (b["u"] + b["width"])[None, :]
    av0, av1 = a["v_top"][:, None], a["v_bottom"][:, None] + 1
    bv0, bv1 = b["v_top"][None, :], b["v_bottom"][None, :] + 1
    iw = np.clip(np.minimum(au1, bu1) - np.maximum(au0, bu0), 0, None)
    ih = np.clip(np.minimum(av1, bv1) - np.maximum(av0, bv0), 0, None)
    area_a = (au1 - au0) * (av1 - av0)
    area_b = (bu1 - bu0) * (bv1 - bv0)
    smaller = np.maximum(np.minimum(area_a, area_b), 1)
    return (iw * ih) / smaller
