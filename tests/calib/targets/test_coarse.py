"""Coarse-to-fine chessboard detection on large images (calib.targets.coarse).

Accuracy where it can be known: boards rendered by calib.simulate, whose exact corner
pixels are the camera's projection of the board points (``camera.project()``), at
2 Mpx with blur, noise and a strongly distorting lens. The reference detector is
OpenCV's ``findChessboardCornersSB`` with EXHAUSTIVE | ACCURACY at full size (today's
path for small images), run in the same test on the same images; border corners
(on the outer ring of the grid) and interior ones are compared apart.

On the real left set (../shared/data/opencv-left, upscaled 4x to 2560x1920 with
cv2.INTER_CUBIC) the calibration's inlier RMS and rejected share are bounded by the
figures issue 26 measured for full-size SB detection on that set (0.957 px, 2.1 %).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.calibration import CalibrationResult, calibrate_images
from calib.models import make_model
from calib.simulate import render_targets, target_camera
from calib.targets import ChessboardTarget, make_target
from calib.targets.chessboard import SB_FLAGS
from calib.targets.circles import CircleGridTarget, blob_detector
from calib.targets.coarse import FULL_SIDE, grid_spacing, reduction

PATTERN = (9, 6)
BOARD = ChessboardTarget(PATTERN, 20.0)
LEFT = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "opencv-left"


@pytest.fixture(scope="module")
def rendered() -> tuple[list[np.ndarray], list[np.ndarray]]:
    lens = make_model("r1r2", {"k1": -0.08, "k2": -0.04})  # ~9 % at the corners
    camera = target_camera(lens, BOARD, (1600, 1200), 1250.0, views=4, fill=0.55)
    images = render_targets(
        camera,
        BOARD,
        views=[0, 2],
        blur_sigma=1.5,
        noise_sigma=3.0,
        rng=np.random.default_rng(0),
    )
    truth = camera.project()
    return images, [truth[0], truth[2]]


def _aligned_errors(found: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """Per-corner pixel error; the detector may start from either end of the board."""
    e = [np.linalg.norm(f - exact, axis=1) for f in (found, found[::-1])]
    return min(e, key=lambda x: float(x.mean()))


def _border_mask() -> np.ndarray:
    cols, rows = PATTERN
    j, i = np.mgrid[0:rows, 0:cols]
    return ((i == 0) | (i == cols - 1) | (j == 0) | (j == rows - 1)).ravel()


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))


def test_large_images_take_the_coarse_path_small_ones_not() -> None:
    assert reduction((1280, 960)) is None
    assert reduction((FULL_SIDE - 1, 100)) is None
    scale = reduction((2560, 1920))
    assert scale is not None and 0.3 < scale < 0.5


def test_coarse_to_fine_corners_at_least_as_accurate_as_sb_accuracy(rendered) -> None:
    images, truths = rendered
    border = _border_mask()
    ours, sb = [], []
    for image, exact in zip(images, truths, strict=True):
        det = BOARD.detect(image, "rendered")
        assert det.corners is not None, det.reason
        ours.append(_aligned_errors(det.corners, exact))
        found, corners = cv2.findChessboardCornersSB(image, PATTERN, flags=SB_FLAGS)
        assert found
        sb.append(_aligned_errors(corners.reshape(-1, 2).astype(np.float64), exact))
    ours_all, sb_all = np.concatenate(ours), np.concatenate(sb)
    mask = np.tile(border, len(images))
    for part in (mask, ~mask):  # border corners, then interior ones
        assert _rms(ours_all[part]) <= _rms(sb_all[part]), (
            _rms(ours_all[part]),
            _rms(sb_all[part]),
        )
    assert ours_all.max() < 0.1


def test_grid_spacing_is_the_nearest_neighbour_distance() -> None:
    cols, rows = 3, 2
    j, i = np.mgrid[0:rows, 0:cols]
    pts = np.stack([i.ravel() * 10.0, j.ravel() * 4.0], axis=1)
    np.testing.assert_allclose(grid_spacing(pts, (cols, rows)), 4.0)


def test_real_left_set_upscaled_calibrates_as_well_as_full_size_sb() -> None:
    images = [
        (p.name, cv2.resize(cv2.imread(str(p), 0), (2560, 1920), interpolation=cv2.INTER_CUBIC))
        for p in sorted(LEFT.glob("left*.jpg"))
    ]
    detections, result = calibrate_images(images, ChessboardTarget(PATTERN, 1.0))
    assert isinstance(result, CalibrationResult)
    assert all(d.ok for d in detections)
    share = result.n_outliers / len(result.residuals)
    assert result.rms <= 0.957 and share <= 0.021, (result.rms, share)


@pytest.mark.parametrize(("kind", "pattern"), [("circles", "9x7"), ("acircles", "4x11")])
def test_circle_grids_on_large_images_match_the_full_size_search(kind, pattern) -> None:
    """Reference: cv2.findCirclesGrid on the whole full-size image, same blob detector."""
    target = make_target(kind, pattern, 20.0)
    assert isinstance(target, CircleGridTarget)
    lens = make_model("r1r2", {"k1": -0.08, "k2": -0.04})
    camera = target_camera(lens, target, (1600, 1200), 1250.0, views=4, fill=0.55)
    (image,) = render_targets(
        camera, target, views=[0], blur_sigma=1.0, noise_sigma=2.0, rng=np.random.default_rng(1)
    )
    det = target.detect(image, "rendered")
    assert det.corners is not None, det.reason
    found, centres = cv2.findCirclesGrid(
        image, target.pattern, flags=target.flags, blobDetector=blob_detector((1600, 1200))
    )
    assert found
    np.testing.assert_allclose(det.corners, centres.reshape(-1, 2), atol=1e-3)
    assert np.linalg.norm(det.corners - camera.project()[0], axis=1).max() < 0.5
