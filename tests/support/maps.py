"""Cameras and helpers shared by the remap-table tests (tests/calib/maps/test_maps_*.py)."""

from __future__ import annotations

import cv2
import numpy as np

from calib import Intrinsics
from calib.maps import RemapTables
from calib.models import LensModel

#: The camera of most map tests (the 1920x1080 one is tests.support.lenses.HD).
SIZE = (640, 480)
K = Intrinsics(520.0, 0.0, 515.0, 322.3, 236.8)

#: A small camera for the tests that walk many lenses.
K_SMALL = Intrinsics(130.0, 0.0, 128.0, 80.3, 59.6)
SIZE_SMALL = (160, 120)


def opencv_coefficients(model: LensModel) -> np.ndarray:
    dist = model.opencv_coefficients()
    assert dist is not None
    return dist


def xy(tables: RemapTables) -> tuple[np.ndarray, np.ndarray]:
    """The x and y tables of a ``"float32"`` table pair."""
    assert tables.map2 is not None
    return tables.map1, tables.map2


def bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear interpolation in float64 (cv2.remap quantises its weights)."""
    x0 = np.clip(np.floor(x).astype(int), 0, image.shape[1] - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, image.shape[0] - 2)
    fx, fy = x - x0, y - y0
    img = image.astype(np.float64)
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


ROTATION = cv2.Rodrigues(np.array([0.02, -0.03, 0.01]))[0]


#: A rotation about the optical axis only: rows of the output stay at one depth
#: but not at one height (the kernels' affine-row case; ROTATION tilts them).
ROLL = cv2.Rodrigues(np.array([0.0, 0.0, 0.05]))[0]


def every_pixel(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``(u, v)``, each ``(H, W)``: the pixel centres of an image of ``size``."""
    return np.meshgrid(np.arange(size[0], dtype=float), np.arange(size[1], dtype=float))
