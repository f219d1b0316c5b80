"""Wide-angle calibration (issue 24): the simulator's OpenCV fisheye cameras, 140 and 160 degrees.

References: the simulator's truth (an OpenCV fisheye lens, ``kannala-brandt``, with
known intrinsics and poses; the corners are its exact projections plus Gaussian
noise of 0.1 px per coordinate) and ``cv2.fisheye.calibrate`` run on the same
corners in the same test (OpenCV's own Kannala-Brandt calibration, skew fixed,
its default start). Ray errors are measured with :func:`calib.simulate.ray_error`
(a fit's rays against the truth's after the best rotation, in pixels) over the
grid pixels inside the fit's coverage hull: the field its corners covered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import pytest

from calib.calibration import CalibrationResult, ModelComparison, calibrate
from calib.calibration.plausible import corner_angle, corner_validity, folding_reason
from calib.camera import Intrinsics, pixel_grid
from calib.checks.diff import projection_diff
from calib.checks.uncertainty import projection_uncertainty
from calib.checks.verify import verify
from calib.errors import CalibrationError
from calib.models import MODELS, make_model
from calib.profiles import Profile
from calib.projections import ANGULAR
from calib.simulate import VirtualCamera, ray_error, render_chessboards, wide_angle_camera
from calib.targets import ChessboardTarget
from calib.targets.views import View
from tests.support.lenses import WIDE_FIELDS, WIDE_NOISE_PX, wide_views

NOISE_PX = WIDE_NOISE_PX
FIELDS = WIDE_FIELDS


@dataclass(frozen=True)
class _Wide:
    camera: VirtualCamera
    views: list[View]
    comparison: ModelComparison
    noise_rms: float  # RMS of the noise actually drawn, per corner (both coordinates)
    opencv_rms: float
    opencv_intrinsics: Intrinsics
    opencv_coefficients: np.ndarray
    covered: np.ndarray  # grid pixels inside the auto fit's coverage hull

    @property
    def auto(self) -> CalibrationResult:
        return self.comparison.fits[self.comparison.selection["auto"]]


@cache
def _wide(field: float) -> _Wide:
    cam, views = wide_views(field, seed=24)
    exact = np.concatenate(cam.project())
    noisy = np.concatenate([v.image_points for v in views])
    noise_rms = math.sqrt(float(np.mean(np.sum((noisy - exact) ** 2, axis=1))))
    comparison = calibrate(views, cam.image_size, "auto")
    assert isinstance(comparison, ModelComparison)
    obj = [v.object_points.reshape(-1, 1, 3) for v in views]
    img = [v.image_points.reshape(-1, 1, 2) for v in views]
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, D, _, _ = cv2.fisheye.calibrate(
        obj, img, cam.image_size, np.eye(3), np.zeros(4), flags=flags, criteria=criteria
    )
    auto = comparison.fits[comparison.selection["auto"]]
    grid = pixel_grid(cam.image_size, 64, 48).reshape(-1, 2)
    assert auto.covariance is not None
    covered = grid[auto.covariance.covers(grid)]
    return _Wide(
        cam, views, comparison, noise_rms, float(rms), Intrinsics.from_matrix(K), D.ravel(), covered
    )


@pytest.mark.parametrize("field", FIELDS)
def test_auto_fit_is_closed_form_angular_and_reaches_the_noise(field: float) -> None:
    w = _wide(field)
    auto = w.auto
    assert MODELS[auto.model.id].projection == ANGULAR
    assert MODELS[auto.model.id].closed_form_inverse  # piecewise-theta, not kannala-brandt
    assert auto.verdict is not None and auto.verdict.status == "pass", auto.verdict
    assert auto.n_outliers == 0 and auto.convergence.success
    # OpenCV's RMS is sqrt(sum |r|^2 / N), ours too. The fit cannot beat the noise
    # by more than its degrees of freedom allow (~ 1 - p / 2N) and must not be worse
    # than OpenCV's own fisheye calibration on the same corners.
    assert auto.rms == pytest.approx(w.noise_rms, rel=0.05)
    assert auto.rms <= w.opencv_rms * 1.002
    kb = w.comparison.fits["kannala-brandt"]
    assert kb.rms == pytest.approx(w.opencv_rms, rel=1e-3)  # the same model, the same optimum


@pytest.mark.parametrize("field", FIELDS)
def test_rays_match_the_truth_over_the_covered_field(field: float) -> None:
    w = _wide(field)
    assert len(w.covered) > 0.8 * 64 * 48  # the corners cover most of the image
    ours = ray_error(w.camera, w.auto.intrinsics, w.auto.model, w.covered)
    lens = make_model("kannala-brandt", w.opencv_coefficients)
    theirs = ray_error(w.camera, w.opencv_intrinsics, lens, w.covered)
    # what the data determine: the fit's own 1-sigma projection uncertainty (worst
    # direction), about 0.2 px over this field at 0.1 px of corner noise
    sigma = projection_uncertainty(w.auto.to_profile(), w.covered)
    assert np.isfinite(ours).all() and np.isfinite(theirs).all() and np.isfinite(sigma).all()
    # Within the noise: the ray error is of the corner noise's size (six seeds at
    # 160 deg: median 0.08-0.21 px, p95 0.18-0.37 px) ...
    assert np.median(ours) < 2.5 * NOISE_PX
    assert np.percentile(ours, 95) < 5 * NOISE_PX
    # ... it is what the fit's covariance predicts (RMS ratio 0.5-1.2 over those seeds) ...
    ratio = float(np.sqrt(np.mean(ours**2)) / np.sqrt(np.mean(sigma**2)))
    assert 0.3 < ratio < 2.0, ratio
    # ... and as close to the truth as OpenCV's calibration of the true model, up to
    # that uncertainty (the two differ by less than it).
    assert np.median(ours) <= np.median(theirs) + 0.5 * np.median(sigma)
    assert np.percentile(ours, 95) <= np.percentile(theirs, 95) + np.median(sigma)


@pytest.mark.parametrize("field", FIELDS)
def test_selection_prefers_the_angular_models_and_says_why(field: float) -> None:
    w = _wide(field)
    fits, sel = w.comparison.fits, w.comparison.selection
    assert set(fits) >= {"piecewise-theta", "kannala-brandt", "r2r4", "piecewise-4"}
    assert sel["gaic"] in ("piecewise-theta", "kannala-brandt")
    angular = min(fits["piecewise-theta"].gaic, fits["kannala-brandt"].gaic)
    for key in ("r2r4", "r1r2", "piecewise", "piecewise-3", "piecewise-4", "opencv5"):
        # the radial models cannot follow the 160 degree field: every one is worse
        assert fits[key].gaic > angular, key
        assert fits[key].rms_all > 1.2 * fits["piecewise-theta"].rms_all, key


def test_field_coverage_warns_when_the_corners_stay_in_the_centre() -> None:
    w = _wide(160.0)
    assert "field_coverage" not in {r.check for r in w.auto.verdict.reasons}
    inner = w.views[:5]  # the central board and the ring half way out
    fit = calibrate(inner, w.camera.image_size, "piecewise-theta")
    assert isinstance(fit, CalibrationResult)
    reasons = {r.check: r for r in fit.verdict.reasons}
    assert "field_coverage" in reasons and reasons["field_coverage"].level == "warn"
    assert "outer field" in reasons["field_coverage"].message
    assert reasons["field_coverage"].value < 0.85


def test_corners_beyond_90_degrees_are_refused() -> None:
    # 200 degrees of diagonal: the boards aimed into the image corners reach behind
    # the camera, which perspective coordinates X/Z (the refinement's) cannot hold.
    cam = wide_angle_camera(200.0)
    with pytest.raises(CalibrationError, match="90 degrees"):
        calibrate(cam.views(NOISE_PX, np.random.default_rng(0)), cam.image_size, "kannala-brandt")


def test_checks_work_on_the_angular_profile() -> None:
    w = _wide(160.0)
    profile = w.auto.to_profile()
    # the field the corners covered, in the profile: the image corners are 80 deg off
    # the axis through the truth (the camera is built so), the corners reach 77 deg
    assert profile.quality["corners_angle_deg"] == pytest.approx(80.0, abs=0.5)
    assert 0.9 * 80.0 < profile.quality["points_angle_deg"] < 80.0
    # uncertainty: positive over the covered field (its size: the test above)
    assert (projection_uncertainty(profile, w.covered) > 0).all()
    # verify: fresh views of the same camera pass, at the noise level
    fresh = w.camera.views(NOISE_PX, np.random.default_rng(99))[::3]
    check = verify(profile, fresh)
    assert check.verdict == "pass"
    assert check.rms == pytest.approx(w.noise_rms, rel=0.2)
    # diff: against OpenCV's calibration of the same corners, within the noise
    cv_profile = Profile(
        w.opencv_intrinsics,
        make_model("kannala-brandt", w.opencv_coefficients),
        w.camera.image_size,
    )
    diff = projection_diff(profile, cv_profile)  # cv_profile has no coverage: the whole image
    assert diff.fit_region == "image"
    inside = diff.stats(
        profile.covariance.covers(diff.pixels.reshape(-1, 2)).reshape(diff.difference.shape)
    )
    assert inside["median"] is not None and inside["median"] < NOISE_PX


def test_rendered_wide_board_is_found_where_the_truth_puts_it() -> None:
    cam = wide_angle_camera(160.0)
    view = 5  # a board aimed into an image corner, 75 degrees off the axis
    (image,) = render_chessboards(cam, (11, 8), 25.0, views=[view], blur_sigma=0.6)
    found = ChessboardTarget((11, 8), 25.0).detect(image, "corner")
    assert found.corners is not None, found.reason
    error = np.linalg.norm(found.corners.reshape(-1, 2) - cam.project()[view], axis=1)
    # the detector on squares compressed at 75 degrees: measured median 0.11 px, max 0.24 px
    assert np.median(error) < 0.15 and error.max() < 0.3


@pytest.mark.realdata
def test_real_boards_keep_the_radial_models(shared_data) -> None:
    # OpenCV's right camera (640x480, image corners ~37 deg off the axis): the angular
    # fits are as good as the radial ones there (measured GAIC 63.26 for piecewise-theta
    # against 63.29 for piecewise-3, noise), so auto keeps the radial model and says why.
    from calib.targets import load_image, views_from_detections

    board = ChessboardTarget((9, 6), 1.0)
    paths = sorted((shared_data / "opencv-left").glob("right*.jpg"))
    views, size = views_from_detections([board.detect(load_image(p), p.name) for p in paths], board)
    result = calibrate(views, size, "auto")
    assert isinstance(result, ModelComparison)
    sel = result.selection
    assert MODELS[result.best.model.id].projection != ANGULAR
    assert MODELS[result.best.model.id].closed_form_inverse
    assert "a perspective model holds the field" in sel["auto_field"]
    fits = result.fits
    assert fits["piecewise-theta"].usable and fits["kannala-brandt"].usable
    # neither family fits these boards better than the other by more than noise
    assert fits["piecewise-theta"].rms == pytest.approx(fits["piecewise-3"].rms, rel=0.02)


def test_validity_is_judged_in_theta_to_corners_beyond_90_degrees() -> None:
    # An equidistant-like lens whose image corners are 100 degrees off the axis: they
    # have no perspective radius, yet the lens is valid there (theta h(theta) increases
    # to 180 degrees), so the corners count as reached.
    lens = make_model("kannala-brandt", {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 0.00002})
    w, h = 1024, 768
    theta_corner = math.radians(100.0)
    f = math.hypot(w / 2, h / 2) / float(lens.distorted_radius(theta_corner))
    K = Intrinsics(f, 0.0, f, (w - 1) / 2, (h - 1) / 2)
    assert corner_angle(K, lens, (w, h)) == pytest.approx(theta_corner, abs=1e-9)
    r_corners, _, monotonic = corner_validity(K, lens, (w, h))
    assert math.isinf(r_corners) and monotonic
    # a lens that folds at 60 degrees does not reach them, and a fit whose points
    # go beyond its fold is not usable, both said in degrees
    folding = make_model("kannala-brandt", {"k1": -0.3, "k2": 0.0, "k3": 0.0, "k4": 0.0})
    assert math.degrees(folding.valid_angle()) == pytest.approx(60.0, abs=0.5)  # 1 - 0.9 t^2 = 0
    assert not corner_validity(K, folding, (w, h))[2]
    reason = folding_reason(folding, math.tan(math.radians(70.0)), "kb")
    assert reason is not None and "70.00 deg" in reason
