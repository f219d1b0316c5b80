"""The report's measuring-plane figures: a plane's metric view, its extent, pose and mm sigma.

The scene is tests/support/planes.py (the simulator's camera over a conveyor, a 3 mm
9x6 board on it). References: the plane's own object points (its extent, computed
here), the simulator's true conveyor pose (distance, tilt), OpenCV's undistortPoints
through the true lens (the mm per pixel at the image centre, intersected by hand) and
pixels_to_plane at the target's own pixels (the sigma the figure maps over the extent).
"""

from __future__ import annotations

import math
import re
from functools import cache

import cv2
import numpy as np
import pytest

from calib.errors import InvalidInputError
from calib.planes import Plane, estimate_plane, pixels_to_plane
from calib.points import rotation_matrix
from calib.profiles import Profile
from calib.report import Report, make_report
from calib.report.plane_figure import NO_COVARIANCE
from tests.support import planes as sim


@cache
def _profile() -> Profile:
    return sim.calibrated(0.2, np.random.default_rng(5)).to_profile()


@cache
def _plane() -> Plane:
    rng = np.random.default_rng(7)
    pixels = sim.board_pixels() + rng.normal(0.0, 0.2, (len(sim.board_pixels()), 2))
    return estimate_plane(
        _profile(), sim.TARGET.object_points(), pixels, thickness=sim.THICKNESS_MM
    )


@cache
def _report() -> Report:
    return make_report(_profile(), planes={"belt": _plane()}, planes_note="Given by the test.")


def _opencv_dist() -> np.ndarray:
    """The true r2r4 lens as OpenCV's coefficients (k1, k2, 0, 0, 0)."""
    params = sim.camera().model.params
    return np.array([params["k1"], params["k2"], 0.0, 0.0, 0.0])


def _number(caption: str, pattern: str) -> float:
    found = re.search(pattern, caption)
    assert found, (pattern, caption)
    return float(found.group(1))


def test_plane_figure_shows_the_extent_its_target_covered_in_mm() -> None:
    fig = _report().figure("plane-belt")
    obj = sim.TARGET.object_points()
    lo, hi = obj[:, :2].min(axis=0), obj[:, :2].max(axis=0)  # 0..200 x 0..125 mm
    extent = re.search(
        r"X (\S+) to (\S+) mm, Y (\S+) to (\S+) mm \((\S+) × (\S+) mm, (\d+) points", fig.caption
    )
    assert extent, fig.caption
    got = [float(v) for v in extent.groups()]
    np.testing.assert_allclose(got[:4], [lo[0], hi[0], lo[1], hi[1]], atol=1e-9)
    np.testing.assert_allclose(got[4:6], hi - lo, atol=1e-9)
    assert int(got[6]) == len(obj)
    assert "Given by the test." in fig.caption
    image = cv2.imdecode(np.frombuffer(fig.png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[1] > 800


def test_plane_figure_pose_and_scale_match_the_truth() -> None:
    fig = _report().figure("plane-belt")
    truth = sim.scene()
    R = rotation_matrix(truth.rvec)
    n = R[:, 2]
    distance = abs(float(n @ truth.tvec))
    tilt = math.degrees(math.acos(abs(n[2])))
    assert _number(fig.caption, r"Pose: (\S+) mm from") == pytest.approx(distance, rel=2e-3)
    assert _number(fig.caption, r"tilted (\S+)° from") == pytest.approx(tilt, abs=0.1)
    assert _number(fig.caption, r"RMS (\S+) px") == pytest.approx(_plane().rms_px, rel=5e-3)
    # OpenCV: the true lens's rays of the centre +-0.5 px, met with the true conveyor by hand
    cam = sim.camera()
    w, h = cam.image_size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    steps = c + np.array([[-0.5, 0.0], [0.5, 0.0], [0.0, -0.5], [0.0, 0.5]])
    xy = cv2.undistortPoints(steps.reshape(-1, 1, 2), cam.intrinsics.K, _opencv_dist()).reshape(
        -1, 2
    )
    rays = np.concatenate([xy, np.ones((4, 1))], axis=1)
    hits = rays * ((n @ truth.tvec) / (rays @ n))[:, None]
    on_plane = (hits - truth.tvec) @ R  # R^T (X - t), row-wise
    du, dv = on_plane[1, :2] - on_plane[0, :2], on_plane[3, :2] - on_plane[2, :2]
    scale = math.sqrt(abs(du[0] * dv[1] - du[1] * dv[0]))
    got = _number(fig.caption, r"(\S+) mm per pixel at the image centre")
    assert got == pytest.approx(scale, rel=5e-3)  # the calibration's noise, 0.2 px


def test_plane_sigma_over_the_extent_agrees_with_pixels_to_plane() -> None:
    # The figure's sigma is over a grid spanning the target's extent (its corners are
    # target points): its max and min bracket pixels_to_plane's at the pixels of the
    # conveyor points under the target's points (OpenCV's projectPoints, the true
    # camera and conveyor; not the board face's pixels, 3 mm nearer the camera).
    fig = _report().figure("plane-belt")
    cam, truth = sim.camera(), sim.scene()
    under = sim.TARGET.object_points() * np.array([1.0, 1.0, 0.0])
    pixels, _ = cv2.projectPoints(under, truth.rvec, truth.tvec, cam.intrinsics.K, _opencv_dist())
    measured = pixels_to_plane(_profile(), _plane(), pixels.reshape(-1, 2))
    assert measured.covariance is not None
    worst = np.sqrt(np.linalg.eigvalsh(measured.covariance)[:, -1])
    top = _number(fig.caption, r"max (\S+) mm")
    low = _number(fig.caption, r"min (\S+) mm")
    median = _number(fig.caption, r"median (\S+) mm")
    assert top == pytest.approx(float(worst.max()), rel=0.02)
    assert low <= float(worst.min()) * 1.01
    assert low < median < top
    assert float(np.median(worst)) == pytest.approx(median, rel=0.3)


def test_a_profile_without_covariance_says_to_recalibrate() -> None:
    truth = sim.true_profile()  # no covariance
    plane = estimate_plane(truth, sim.TARGET.object_points(), sim.board_pixels())
    report = make_report(truth, planes={"bare": plane})
    fig = report.figure("plane-bare")
    assert NO_COVARIANCE in fig.caption and "max" not in fig.caption
    page = report.html()
    assert 'id="plane-bare"' in page
    # after the tables, like the other trust pictures
    assert page.index('id="tables"') < page.index('id="plane-bare"')


def test_no_planes_no_plane_figure_and_a_plane_of_another_size_is_refused() -> None:
    assert not [f for f in make_report(_profile()).figures if f.key.startswith("plane-")]
    other = Plane(**{**_plane().__dict__, "image_size": (800, 600)})
    with pytest.raises(InvalidInputError, match=r"plane 'wide'.*800x600"):
        make_report(_profile(), planes={"wide": other})
