"""A tiny hand-made frame for the UON channel tests: no renderer, known geometry."""

import numpy as np

from services.common.geometry import LAF_CAMERA_2048

W, H = 256, 128
CAM = LAF_CAMERA_2048.scaled(W)


def scene():
    """Grey road below row 64, black above, a red 16x10 block at rows 90..99, columns 64..79."""
    img = np.zeros((H, W, 3), np.uint8)
    img[64:] = 100
    img[90:100, 64:80] = (255, 0, 0)
    return img
