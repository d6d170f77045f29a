"""The detection overlay in the style of the paper's Fig. 1: stixels drawn over the left image,
coloured by distance from red (near) to green (far).

Example:
    >>> import numpy as np
    >>> from services.common.stixels import make_columns
    >>> img = np.zeros((20, 40, 3), np.uint8)
    >>> cols = make_columns(1, u=[4], width=[8], v_top=[5], v_bottom=[14], distance_m=[5.0])
    >>> out = draw_stixels(img, cols)
    >>> tuple(int(c) for c in out[10, 8]), tuple(int(c) for c in out[0, 0])  # filled red (RGB), untouched
    ((255, 0, 0), (0, 0, 0))
"""

from __future__ import annotations

import cv2
import numpy as np


def distance_colour(distance_m, near_m: float = 5.0, far_m: float = 80.0) -> np.ndarray:
    """(n, 3) uint8 RGB: red at ``near_m`` and closer, through yellow, to green at ``far_m`` and beyond."""
    d = np.asarray(distance_m, np.float64).reshape(-1)
    t = np.clip((np.where(np.isfinite(d), d, far_m) - near_m) / max(far_m - near_m, 1e-9), 0.0, 1.0)
    r = np.clip(2.0 * (1.0 - t), 0.0, 1.0)
    g = np.clip(2.0 * t, 0.0, 1.0)
    return (np.stack([r, g, np.zeros_like(t)], axis=1) * 255).round().astype(np.uint8)


def draw_stixels(image: np.ndarray, cols: dict[str, np.ndarray], alpha: float = 1.0,
                 near_m: float = 5.0, far_m: float = 80.0, outline: bool = True) -> np.ndarray:
    """Copy of ``image`` ((H, W, 3) RGB uint8, or grey) with the stixels filled by distance colour.

    ``alpha`` < 1 blends the fill with the image; a dark outline keeps neighbouring stixels apart.
    """
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.dtype != np.uint8:
        top = max(float(np.percentile(img, 99.9)), 1.0)
        img = np.clip(img.astype(np.float32) * (255.0 / top), 0, 255).astype(np.uint8)
    out = img.copy()
    fill = out.copy()
    colours = distance_colour(cols["distance_m"], near_m, far_m)
    for i in range(len(cols["u"])):
        p0 = (int(cols["u"][i]), int(cols["v_top"][i]))
        p1 = (int(cols["u"][i] + cols["width"][i] - 1), int(cols["v_bottom"][i]))
        cv2.rectangle(fill, p0, p1, tuple(int(c) for c in colours[i]), -1)
    out = cv2.addWeighted(fill, alpha, out, 1.0 - alpha, 0.0) if alpha < 1.0 else fill
    if outline:
        for i in range(len(cols["u"])):
            p0 = (int(cols["u"][i]), int(cols["v_top"][i]))
            p1 = (int(cols["u"][i] + cols["width"][i] - 1), int(cols["v_bottom"][i]))
            if p1[0] - p0[0] >= 3 and p1[1] - p0[1] >= 3:
                cv2.rectangle(out, p0, p1, (40, 40, 40), 1)
    return out
