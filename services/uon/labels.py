"""Mapping between Lost and Found label ids and UON class indices.

Lost and Found ``labelIds``: 0 background, 1 free space, >= 2 an obstacle class.
UON class indices follow :data:`proto.messages.UON_CLASSES`: 0 free space, 1 obstacle, 2 background.
The mapping back (:func:`labels_from_classes`) keeps what the metric needs: obstacle, free space, neither.
"""

from __future__ import annotations

import numpy as np

from proto.messages import UON_CLASSES

FREE = UON_CLASSES.index("free_space")
OBSTACLE = UON_CLASSES.index("obstacle")
BACKGROUND = UON_CLASSES.index("background")

_LUT = np.full(256, OBSTACLE, dtype=np.uint8)
_LUT[0] = BACKGROUND
_LUT[1] = FREE


def classes_from_labels(labels: np.ndarray) -> np.ndarray:
    """(H, W) Lost and Found label ids (uint8 or wider, >= 0) -> (H, W) uint8 UON class indices.

    Example:
        >>> classes_from_labels(np.array([[0, 1, 2, 7]], dtype=np.uint8)).tolist()
        [[2, 0, 1, 1]]
    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"labels must be (H, W), got shape {labels.shape}")
    if labels.dtype != np.uint8:
        if labels.size and labels.min() < 0:
            raise ValueError("labels must be >= 0")
        labels = np.minimum(labels, 255).astype(np.uint8)
    return _LUT[labels]


_LABEL_OF_CLASS = np.zeros(len(UON_CLASSES), dtype=np.uint8)
_LABEL_OF_CLASS[FREE] = 1
_LABEL_OF_CLASS[OBSTACLE] = 2


def labels_from_classes(classes: np.ndarray) -> np.ndarray:
    """(H, W) UON class indices -> (H, W) uint8 Lost and Found label ids (obstacle = 2), so frames
    known only by their classes can be judged by the metric of record (:mod:`services.eval.metric`).

    Example:
        >>> labels_from_classes(np.array([[2, 0, 1]], dtype=np.uint8)).tolist()
        [[0, 1, 2]]
    """
    classes = np.asarray(classes)
    if classes.ndim != 2:
        raise ValueError(f"classes must be (H, W), got shape {classes.shape}")
    if classes.size and (classes.min() < 0 or classes.max() >= len(UON_CLASSES)):
        raise ValueError(f"classes must be UON class indices 0..{len(UON_CLASSES) - 1}")
    return _LABEL_OF_CLASS[classes.astype(np.intp)]
