"""Synthetic checkerboard photographs for the service tests.

An ideal (undistorted) view of a planar board is rendered with
``cv2.warpPerspective`` through the pose homography ``A [r1 r2 t]``, then
distorted with the lens through :func:`calib.maps.distort_image`, so the
corners the detector finds follow the true model.
"""

from __future__ import annotations

import cv2
import numpy as np

from calib.camera import Intrinsics
from calib.maps import distort_image
from calib.models import LensModel, make_model
from calib.profile import Profile

SIZE = (640, 480)
PATTERN = (9, 6)  # inner corners
SQUARE = 1.0
K_TRUE = Intrinsics(520.0, 0.0, 515.0, 321.0, 238.5)
LENS_TRUE = make_model("r2r4", {"k1": -0.18, "k2": 0.05})
#: (rx, ry, rz) Rodrigues and (tx, ty, tz): boards filling a good part of the view.
POSES = [
    ((0.25, -0.2, 0.05), (-4.0, -2.8, 13.0)),
    ((-0.3, 0.25, -0.1), (-4.5, -3.0, 14.0)),
    ((0.1, 0.35, 0.2), (-4.5, -3.4, 15.5)),
    ((-0.35, -0.3, 0.0), (-4.2, -2.2, 13.5)),
    ((0.4, 0.1, -0.15), (-3.8, -3.2, 14.5)),
    ((0.0, -0.45, 0.1), (-4.0, -2.6, 13.0)),
]


def true_profile() -> Profile:
    return Profile(K_TRUE, LENS_TRUE, SIZE)


def board_image(
    rvec: tuple[float, float, float],
    tvec: tuple[float, float, float],
    lens: LensModel = LENS_TRUE,
    size: tuple[int, int] = SIZE,
) -> np.ndarray:
    """A grayscale photograph of the board at pose (rvec, tvec) through ``lens``."""
    cols, rows = PATTERN
    px = 40  # texture pixels per square
    tex = np.full(((rows + 3) * px, (cols + 3) * px), 255, np.uint8)
    for j in range(rows + 1):
        for i in range(cols + 1):
            if (i + j) % 2 == 0:
                y0, x0 = (j + 1) * px, (i + 1) * px
                tex[y0 : y0 + px, x0 : x0 + px] = 0
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    H = K_TRUE.K @ np.column_stack([R[:, 0], R[:, 1], np.asarray(tvec, float)])
    # texture pixel (centre origin) -> board units, corner (0,0) at texture (2px - 0.5)
    S = np.array(
        [
            [SQUARE / px, 0, -(2 * px - 0.5) * SQUARE / px + SQUARE],
            [0, SQUARE / px, -(2 * px - 0.5) * SQUARE / px + SQUARE],
            [0, 0, 1],
        ]
    )
    ideal = cv2.warpPerspective(tex, H @ S, size, flags=cv2.INTER_AREA, borderValue=128)
    return distort_image(ideal, K_TRUE, lens)


def board_pngs(n: int = len(POSES)) -> list[tuple[str, bytes]]:
    out = []
    for k, (rvec, tvec) in enumerate(POSES[:n]):
        ok, buf = cv2.imencode(".png", board_image(rvec, tvec))
        assert ok
        out.append((f"view{k}.png", buf.tobytes()))
    return out
