"""A flat road under the Lost and Found camera for the compositor tests: free space to 120 m, background above."""

import numpy as np

from services.common.bands import road_row
from services.common.geometry import LAF_CAMERA_2048
from services.uon.composite import depth_map
from services.uon.labels import BACKGROUND, FREE

CAM = LAF_CAMERA_2048.scaled(1024)


def road_frame(cam=CAM, value=90.0):
    """(image float32, classes, instances, depth) of a uniform grey road seen by ``cam``."""
    h, w = cam.height, cam.width
    image = np.full((h, w, 3), value, np.float32)
    classes = np.full((h, w), BACKGROUND, np.uint8)
    classes[int(np.ceil(road_row(120.0, cam))):] = FREE
    return image, classes, np.zeros((h, w), np.int32), depth_map(cam, (h, w))
