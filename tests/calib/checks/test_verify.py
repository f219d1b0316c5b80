"""Verification (drift check) against OpenCV's own pose fit on the same points.

The reference: the profile is an r2r4 lens, which is OpenCV's (k1, k2, 0, 0, 0);
``cv2.solvePnP`` + ``cv2.solvePnPRefineLM`` fit each board's pose with that
camera fixed, and ``cv2.projectPoints`` gives the residuals. Our fit, through
our own projection, must reach the same RMS.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from calib.camera import Intrinsics
from calib.checks.verify import verify, verify_detections
from calib.errors import InvalidInputError
from calib.models import make_model
from calib.profiles import Profile
from calib.simulate import VirtualCamera, chessboard_camera, render_chessboards
from calib.targets import ChessboardTarget, View, detect_images

LENS = make_model("r2r4", {"k1": -0.3, "k2": 0.1})
CAMERA = chessboard_camera(LENS, views=5)
PROFILE = Profile(CAMERA.intrinsics, LENS, CAMERA.image_size)


def _drifted(**changes: float) -> VirtualCamera:
    K = CAMERA.intrinsics
    values = {**K.to_dict(), **changes}
    return VirtualCamera(
        Intrinsics(**values),
        LENS,
        CAMERA.rvecs,
        CAMERA.tvecs,
        CAMERA.object_points,
        CAMERA.image_size,
    )


def _opencv_rms(profile: Profile, views: list[View]) -> float:
    K = profile.intrinsics.K
    dist = np.array([*profile.model.opencv_coefficients()])  # type: ignore[misc]
    squares = []
    for v in views:
        obj, img = v.object_points, v.image_points
        _, r, t = cv2.solvePnP(obj, img, K, dist)
        r, t = cv2.solvePnPRefineLM(obj, img, K, dist, r, t, criteria=(3, 200, 1e-14))
        proj, _ = cv2.projectPoints(obj, r, t, K, dist)
        squares.append(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))
    return math.sqrt(float(np.mean(np.concatenate(squares))))


def test_unchanged_camera_passes_at_the_noise_level() -> None:
    views = CAMERA.views(0.3, np.random.default_rng(2))
    result = verify(PROFILE, views, max_rms_px=1.0)
    assert result.verdict == "pass"
    # 2-D error of 0.3 px per coordinate, 6 of 2N degrees of freedom taken by the pose.
    assert result.rms == pytest.approx(0.3 * math.sqrt(2 * (1 - 6 / (2 * 54))), rel=0.15)
    assert result.rms == pytest.approx(_opencv_rms(PROFILE, views), rel=1e-6)
    assert len(result.views) == 5 and all(v.points == 54 for v in result.views)
    d = result.to_dict()
    assert set(d) >= {"verdict", "rms", "worst", "per_view_rms", "max_rms_px"}


# The poses absorb most of a drift (a focal change moves the board, a principal
# point shift tilts it); measured RMS of the remainder on exact points: 0.247 px
# for +5 % focus, 0.087 px for a 15 px shift. They fail a threshold below that
# and an unchanged camera passes it with residuals at rounding level.
@pytest.mark.parametrize(
    ("changes", "threshold"),
    [
        ({"alpha": 560.0 * 1.05, "beta": 560.0 * 1.05}, 0.1),
        ({"u0": 319.5 + 12.0, "v0": 239.5 - 9.0}, 0.05),
    ],
    ids=["focus-5-percent", "principal-point-15px"],
)
def test_known_drift_is_found(changes: dict[str, float], threshold: float) -> None:
    views = _drifted(**changes).views()  # exact points of the changed camera
    result = verify(PROFILE, views, max_rms_px=threshold)
    assert result.rms == pytest.approx(_opencv_rms(PROFILE, views), rel=1e-4)
    assert result.rms > threshold and result.verdict == "fail"
    assert result.worst.worst_px >= result.rms
    unchanged = verify(PROFILE, CAMERA.views(), max_rms_px=threshold)
    assert unchanged.verdict == "pass" and unchanged.rms < 1e-8


def test_threshold_and_input_errors() -> None:
    views = CAMERA.views()
    with pytest.raises(InvalidInputError, match="max_rms_px"):
        verify(PROFILE, views, max_rms_px=0.0)
    with pytest.raises(InvalidInputError, match="no views"):
        verify(PROFILE, [])
    short = View("short", views[0].object_points[:3], views[0].image_points[:3])
    with pytest.raises(InvalidInputError, match="needs >= 4"):
        verify(PROFILE, [short])
    folding = Profile(
        CAMERA.intrinsics, make_model("r2r4", {"k1": -3.0, "k2": 0.0}), CAMERA.image_size
    )
    with pytest.raises(InvalidInputError, match="valid region"):
        verify(folding, views)


def test_images_through_the_calibration_detection() -> None:
    images = render_chessboards(CAMERA, (9, 6), 25.0, views=[1], supersample=1, blur_sigma=0.5)
    board = ChessboardTarget((9, 6), 25.0)
    detections = detect_images([(f"v{i}.png", im) for i, im in enumerate(images)], board)
    good = verify_detections(PROFILE, detections, board, max_rms_px=0.5)
    assert good.verdict == "pass" and good.rms < 0.2
    swapped = make_model("r2r4", {"k1": -0.2, "k2": 0.05})  # another lens
    bad_profile = Profile(CAMERA.intrinsics, swapped, CAMERA.image_size)
    bad = verify_detections(bad_profile, detections, board, max_rms_px=0.5)
    assert bad.verdict == "fail"
    blank = np.full((480, 640), 128, np.uint8)
    with pytest.raises(InvalidInputError, match="none of the images"):
        verify_detections(PROFILE, detect_images([("blank", blank)], board), board)
