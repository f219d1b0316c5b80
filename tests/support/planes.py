"""A camera over a conveyor with a board of known thickness on it: the measuring-plane scene.

The camera is :func:`calib.simulate.chessboard_camera` (640x480, fx = 560, a 9x6 board of
25 mm squares in 8 tilted calibration poses) with a mild barrel ``r2r4`` lens. The
conveyor is a plane :data:`DISTANCE_MM` in front of the camera, tilted; a board
:data:`THICKNESS_MM` thick lies on it, its face that much nearer the camera. Everything
here is the truth the tests measure against: known conveyor points, their exact pixels,
and the board's exact pixels in the plane view (noised by the tests).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibration import CalibrationResult, calibrate
from calib.camera import FloatArray
from calib.models import make_model
from calib.points import project_points, rotation_matrix
from calib.profiles import Profile
from calib.simulate import VirtualCamera, chessboard_camera, render_targets
from calib.targets import ChessboardTarget

PATTERN = (9, 6)  # inner corners: 9 + 6 odd, so a half turn changes the colours
SQUARE_MM = 25.0
LENS_TRUE = make_model("r2r4", {"k1": -0.2, "k2": 0.05})
THICKNESS_MM = 3.0
DISTANCE_MM = 420.0
#: The conveyor's pose: tilted 25 deg about an oblique axis, turned 10 deg in its plane.
PLANE_RVEC = cv2.Rodrigues(
    cv2.Rodrigues(np.array([0.33, -0.25, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, 0.0, 0.17]))[0]
)[0].ravel()
TARGET = ChessboardTarget(PATTERN, SQUARE_MM)


@cache
def camera() -> VirtualCamera:
    """The calibration camera (the truth) and its 8 board poses."""
    return chessboard_camera(LENS_TRUE, PATTERN, SQUARE_MM, views=8)


def true_profile() -> Profile:
    cam = camera()
    return Profile(cam.intrinsics, cam.model, cam.image_size)


@dataclass(frozen=True)
class Scene:
    """The conveyor (``rvec``, ``tvec``: camera from conveyor) and the board's face on it."""

    rvec: FloatArray
    tvec: FloatArray
    face_tvec: FloatArray


@cache
def scene() -> Scene:
    """The board's centre on the optical axis at :data:`DISTANCE_MM`, its face nearer."""
    R = rotation_matrix(PLANE_RVEC)
    obj = TARGET.object_points()
    centre = (obj.min(axis=0) + obj.max(axis=0)) / 2.0
    face = np.array([0.0, 0.0, DISTANCE_MM]) - R @ centre
    n = R[:, 2]
    away = 1.0 if n @ face > 0 else -1.0
    conveyor = face + away * THICKNESS_MM * n  # the conveyor is farther from the camera
    return Scene(PLANE_RVEC.copy(), conveyor, face)


def board_pixels() -> FloatArray:
    """The board's exact pixels in the plane view (the face, not the conveyor)."""
    cam, s = camera(), scene()
    return project_points(TARGET.object_points(), s.rvec, s.face_tvec, cam.intrinsics, cam.model)


def conveyor_points() -> FloatArray:
    """``(M, 2)`` mm: known conveyor points, a 7 x 5 grid over and around the board."""
    X, Y = np.meshgrid(np.linspace(-40.0, 240.0, 7), np.linspace(-30.0, 160.0, 5))
    return np.stack([X.ravel(), Y.ravel()], axis=1)


def conveyor_pixels() -> FloatArray:
    """The exact pixels of :func:`conveyor_points`."""
    cam, s = camera(), scene()
    pts = np.concatenate([conveyor_points(), np.zeros((len(conveyor_points()), 1))], axis=1)
    return project_points(pts, s.rvec, s.tvec, cam.intrinsics, cam.model)


def calibrated(noise: float, rng: np.random.Generator) -> CalibrationResult:
    """A fit of the truth's lens model on the calibration views with fresh noise."""
    cam = camera()
    fit = calibrate(cam.views(noise, rng), cam.image_size, "r2r4")
    assert isinstance(fit, CalibrationResult)
    return fit


def plane_image(rng: np.random.Generator, noise_sigma: float = 2.0) -> NDArray[np.uint8]:
    """The raw image of the board on the conveyor (calib.simulate.render_targets), noised."""
    cam, s = camera(), scene()
    view = VirtualCamera(
        cam.intrinsics,
        cam.model,
        s.rvec[None],
        s.face_tvec[None],
        TARGET.object_points(),
        cam.image_size,
    )
    return render_targets(view, TARGET, noise_sigma=noise_sigma, rng=rng)[0]
