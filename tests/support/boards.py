"""Synthetic target photographs (chessboards, a ChArUco board) for the service tests and benchmarks, rendered by calib.simulate.

The camera is :func:`calib.simulate.chessboard_camera` (640x480, a 9x6 board
in deterministic tilted poses) with a moderate barrel ``r2r4`` lens; the
images are :func:`calib.simulate.render_chessboards` encoded as PNG.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import cv2
import numpy as np

from calib.calibration import CalibrationResult, calibrate
from calib.camera import Intrinsics
from calib.models import make_model
from calib.profiles import Profile
from calib.simulate import (
    VirtualCamera,
    chessboard_camera,
    render_chessboards,
    render_targets,
    target_camera,
)
from calib.targets import ChessboardTarget, target_from_dict

PATTERN = (9, 6)  # inner corners
SQUARE = 1.0
VIEWS = 6
LENS_TRUE = make_model("r2r4", {"k1": -0.18, "k2": 0.05})


@cache
def camera() -> VirtualCamera:
    return chessboard_camera(LENS_TRUE, PATTERN, SQUARE, views=VIEWS)


K_TRUE: Intrinsics = camera().intrinsics
SIZE: tuple[int, int] = camera().image_size


def true_profile() -> Profile:
    return Profile(K_TRUE, LENS_TRUE, SIZE)


@cache
def fitted_profile() -> Profile:
    """A profile calibrated from noisy exact points of the boards' camera (has a covariance)."""
    cam = camera()
    result = calibrate(cam.views(0.2, np.random.default_rng(11)), cam.image_size, "r2r4")
    assert isinstance(result, CalibrationResult)
    return result.to_profile()


def profile_variant(n: int) -> Profile:
    """The true profile with k2 moved by ``n`` / 1000 (0: the true one): distinct documents,
    so that each import is a version of its own (the same document twice is one version)."""
    k1, k2 = LENS_TRUE.params["k1"], LENS_TRUE.params["k2"]
    return Profile(K_TRUE, make_model("r2r4", {"k1": k1, "k2": k2 + n / 1000}), SIZE)


def board_image(view: int) -> np.ndarray:
    """The grayscale photograph of pose ``view``."""
    return render_chessboards(camera(), PATTERN, SQUARE, views=[view])[0]


@cache
def _pngs() -> tuple[tuple[str, bytes], ...]:
    images = render_chessboards(camera(), PATTERN, SQUARE)
    return tuple(
        (f"view{k}.png", cv2.imencode(".png", image)[1].tobytes()) for k, image in enumerate(images)
    )


def board_pngs(n: int = VIEWS) -> list[tuple[str, bytes]]:
    return list(_pngs()[:n])


#: A ChArUco board (squares 10x7, marker 3/4 of the square) seen through a lens with
#: a closed-form inverse (fast to render); views 2 and 3 see part of it only.
CHARUCO = {
    "target": "charuco",
    "pattern": "10x7",
    "square_size": 20.0,
    "marker_size": 15.0,
    "dictionary": "DICT_5X5_100",
}
CHARUCO_LENS = make_model("r1r2", {"k1": -0.06, "k2": -0.12})
CHARUCO_HIDE = {2: [(400.0, 0.0, 640.0, 480.0)], 3: [(0.0, 0.0, 320.0, 220.0)]}


@cache
def charuco_pngs() -> tuple[tuple[str, bytes], ...]:
    """Five PNGs of :data:`CHARUCO` (views 2 and 3 partly covered)."""
    target = target_from_dict(CHARUCO)
    cam = target_camera(CHARUCO_LENS, target, (640, 480), 520.0, views=5, fill=0.6)
    images = render_targets(cam, target, hide=CHARUCO_HIDE, blur_sigma=0.5)
    return tuple(
        (f"charuco{k}.png", cv2.imencode(".png", image)[1].tobytes())
        for k, image in enumerate(images)
    )


def render_chessboard(
    camera: VirtualCamera,
    view: int,
    pattern: tuple[int, int],
    square_size: float,
    **options: Any,
) -> np.ndarray:
    """One view of a chessboard (:func:`calib.simulate.render_targets`, its options)."""
    return render_targets(camera, ChessboardTarget(pattern, square_size), views=[view], **options)[
        0
    ]
