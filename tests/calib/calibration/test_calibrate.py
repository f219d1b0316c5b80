"""Calibration: Zhang initialisation + full refinement of every model.

Real-data tests reproduce Zhang's published result (his file
calibration-result-zhang-withdistortion.txt) and OpenCV's calibrateCamera on
its sample chessboards; the rest use the virtual cameras of calib.simulate,
whose truth is known exactly.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from calib import MODELS
from calib.calibration import CalibrationResult, ModelComparison, calibrate, calibrate_images
from calib.calibration.plausible import folding_reason
from calib.errors import (
    CalibrationError,
    InvalidInputError,
    InvalidParameterError,
    UnknownModelError,
)
from calib.models import AngularModel, make_model
from calib.models.keys import ALL_FITS
from calib.profiles import Profile
from calib.projections import PERSPECTIVE
from calib.simulate import (
    chessboard_camera,
    radial_error,
    render_chessboards,
    virtual_camera,
)
from calib.targets import ChessboardTarget, Detection, View, load_image, views_from_detections
from calib.targets.pointsfile import zhang_views
from tests.support.lenses import SAMPLES


@pytest.fixture(scope="module")
def zhang(shared_data) -> ModelComparison:
    pf = zhang_views(shared_data / "zhang")
    # The seed's method has no outlier rejection: reproduce its numbers without.
    result = calibrate(list(pf.views), pf.image_size, "all", outlier_rejection=False)
    assert isinstance(result, ModelComparison)
    return result


def _sig4(value: float) -> str:
    return f"{value:.4g}"


# -- real data ------------------------------------------------------------------


@pytest.mark.realdata
def test_zhang_r2r4_reproduces_published_result(zhang: ModelComparison) -> None:
    fit = zhang.fits["r2r4"]
    k = fit.intrinsics
    # Zhang's calibration-result-zhang-withdistortion.txt: alpha gamma beta u0 v0, k1 k2.
    published = {
        "alpha": 832.5,
        "gamma": 0.204494,
        "beta": 832.53,
        "u0": 303.959,
        "v0": 206.585,
        "k1": -0.228601,
        "k2": 0.190353,
    }
    ours = {**k.to_dict(), **fit.model.params}
    for name, value in published.items():
        assert _sig4(ours[name]) == _sig4(value), (name, ours[name], value)
    # J = 144.88 px^2 (RMS 0.3364 px) from the seed's table, within 0.05 %.
    assert math.isclose(fit.J, 144.88, rel_tol=5e-4)
    assert math.isclose(fit.rms, 0.3364, rel_tol=5e-4)
    assert fit.N == 1280
    assert fit.convergence.success
    assert fit.monotonic


@pytest.mark.realdata
def test_zhang_model_family_is_consistent(zhang: ModelComparison, shared_data) -> None:
    fits = zhang.fits
    assert set(fits) == set(ALL_FITS)
    # opencv5 contains r2r4 (p1 = p2 = k3 = 0) and 4 segments contain 2 (knot at r2/2):
    # a full optimisation can only do as well or better.
    assert fits["opencv5"].J <= fits["r2r4"].J + 1e-6
    assert fits["piecewise-4"].J <= fits["piecewise"].J + 1e-6
    for f in fits.values():
        assert f.N == 1280 and f.convergence.success
        assert f.rms == pytest.approx(math.sqrt(f.J / f.N))
        assert f.gaic is not None and f.gmdl is not None
    # r2 is the largest undistorted radius of all points at the final parameters.
    obj = np.c_[zhang_views(shared_data / "zhang").object_points, np.zeros(256)]
    for key in ("piecewise", "piecewise-3", "piecewise-4"):
        assert fits[key].r2 == pytest.approx(_largest_radius(fits[key], obj), rel=1e-12)
    sel = zhang.selection
    assert sel["reference"] == "r2r4"
    assert sel["eps2"] == pytest.approx(fits["r2r4"].J / (1280 - 2))
    assert sel["gaic"] == min(fits, key=lambda k: fits[k].gaic)
    assert sel["gmdl"] == min(fits, key=lambda k: fits[k].gmdl)
    # Zhang's image corners are ~21 deg off the axis: not a wide lens, so auto keeps to
    # the closed-form radial models (the angular ones are scored, not chosen).
    assert "a perspective model holds the field" in sel["auto_field"]
    closed = [
        k
        for k, (mid, _) in ALL_FITS.items()
        if MODELS[mid].closed_form_inverse and MODELS[mid].projection == PERSPECTIVE
    ]
    assert sel["auto"] == min(closed, key=lambda k: fits[k].gaic)
    assert zhang.best is fits[sel["auto"]]


def _largest_radius(fit: CalibrationResult, object_points: np.ndarray) -> float:
    """Largest undistorted normalized radius of the target in the fit's poses."""
    radii = []
    for v in fit.views:
        cam = object_points @ cv2.Rodrigues(v.rvec)[0].T + v.tvec
        radii.append(np.hypot(cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]).max())
    return float(max(radii))


@pytest.mark.realdata
def test_opencv_left_r2r4_matches_calibrate_camera(shared_data) -> None:
    paths = sorted((shared_data / "opencv-left").glob("left*.jpg"))
    board = ChessboardTarget((9, 6), 1.0)
    dets = [board.detect(load_image(p), p.name) for p in paths]
    assert all(d.ok for d in dets), [d.reason for d in dets if not d.ok]
    views, size = views_from_detections(dets, board)
    assert size == (640, 480)
    # OpenCV minimises J over every corner: compare the same objective (no rejection).
    fit = calibrate(views, size, "r2r4", outlier_rejection=False)
    assert isinstance(fit, CalibrationResult)
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32) for v in views]
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    rms_cv, K, dist, _, _ = cv2.calibrateCamera(obj, img, (640, 480), None, None, flags=flags)
    # Same corners, same model: within 2 %; ours adds the skew, so it cannot be worse
    # than OpenCV's optimum by more than float32 rounding of OpenCV's input.
    assert fit.rms == pytest.approx(rms_cv, rel=0.02)
    assert fit.rms <= rms_cv * (1 + 1e-4)
    assert fit.intrinsics.alpha == pytest.approx(K[0, 0], rel=5e-3)
    assert fit.model.params["k1"] == pytest.approx(dist.ravel()[0], abs=0.01)
    # opencv5 against OpenCV's default 5-coefficient model, same rule.
    fit5 = calibrate(views, (640, 480), "opencv5", outlier_rejection=False)
    rms5, *_ = cv2.calibrateCamera(obj, img, (640, 480), None, None)
    assert fit5.rms == pytest.approx(rms5, rel=0.02)


# -- virtual cameras: exact recovery ----------------------------------------------


def _truth_for(model_id: str, camera_number: int = 1):
    """The registry's sample lens, with r2 set to the camera's true largest radius.

    ``piecewise-theta`` takes its knots' span theta2 from the fit's start, not from the
    truth, so its truth is one quadratic h(theta) = 1 - 0.03 theta - 0.02 theta^2, which
    every knot placement's C1 piecewise-quadratic space holds exactly.
    """
    params, options = SAMPLES[model_id]
    if "theta2" in options:
        knots = np.arange(1, options.get("segments", 3) + 1) * options["theta2"] / 3

        def h(t):
            return 1.0 - 0.03 * t - 0.02 * t * t

        params = {"d1": -0.03 - 0.04 * knots[0], **{f"f{i + 1}": h(k) for i, k in enumerate(knots)}}
    if "r2" in options:
        cam = virtual_camera(camera_number)
        radii = []
        for r, t in zip(cam.rvecs, cam.tvecs, strict=True):
            c = cam.object_points @ cv2.Rodrigues(r)[0].T + t
            radii.append(np.hypot(c[:, 0] / c[:, 2], c[:, 1] / c[:, 2]).max())
        options = {**options, "r2": float(max(radii))}
    return make_model(model_id, params, **options)


@pytest.mark.parametrize("model_id", sorted(MODELS))
def test_recovers_every_model_from_noise_free_views(model_id: str) -> None:
    truth = _truth_for(model_id)
    cam = virtual_camera(1, truth)
    fit = calibrate(cam.views(), cam.image_size, model_id)
    assert isinstance(fit, CalibrationResult)
    assert fit.rms < 1e-6
    for name, value in cam.intrinsics.to_dict().items():
        assert getattr(fit.intrinsics, name) == pytest.approx(value, abs=1e-5)
    if isinstance(truth, AngularModel) and "theta2" in truth.options:  # knots of its own
        theta = np.linspace(0.0, fit.model.options["theta2"], 50)
        np.testing.assert_allclose(
            fit.model.angle_function(theta), truth.angle_function(theta), atol=1e-7
        )
    else:
        for name, value in truth.params.items():
            assert fit.model.params[name] == pytest.approx(value, abs=1e-7), name
    if fit.r2 is not None:
        assert fit.r2 == pytest.approx(truth.options["r2"], rel=1e-9)
    for i, v in enumerate(fit.views):
        np.testing.assert_allclose(v.tvec, cam.tvecs[i], atol=1e-6)


def test_piecewise_segments_recover_r2r4_shape() -> None:
    cam = virtual_camera(2)
    for key in ("piecewise", "piecewise-3", "piecewise-4"):
        # Noise-free views: the model's own misfit at the rim (up to 0.45 px for K = 2)
        # is hundreds of noise sigmas; rejection would trim it, so it is off here.
        fit = calibrate(cam.views(), cam.image_size, key, outlier_rejection=False)
        assert isinstance(fit, CalibrationResult)
        assert fit.name == key
        assert fit.model.options["segments"] == (int(key[-1]) if "-" in key else 2)
        # Quadratic segments approximate k1 r^2 + k2 r^4 closely over [0, r2].
        assert radial_error(fit.model, cam.model, fit.r2) < 5e-3


def test_noise_gives_rms_of_the_noise_and_honest_std() -> None:
    cam = virtual_camera(1)
    rng = np.random.default_rng(7)
    alphas, stds = [], []
    for _ in range(6):
        fit = calibrate(cam.views(0.5, rng), cam.image_size, "r2r4")
        assert isinstance(fit, CalibrationResult)
        # RMS = sqrt(J / N) over 2 coordinates of sigma = 0.5 each: 0.5 sqrt(2 (1 - n/2N)).
        dof = 1 - (7 + 30) / (2 * fit.N)
        assert fit.rms == pytest.approx(0.5 * math.sqrt(2 * dof), rel=0.08)
        alphas.append(fit.intrinsics.alpha)
        stds.append(fit.std["alpha"])
        assert set(fit.std) == {"alpha", "gamma", "beta", "u0", "v0", "k1", "k2"}
    # The Jacobian's std of alpha agrees with the scatter over trials (a factor 2 at
    # 6 trials is ~3 sigma of a sample std).
    scatter = float(np.std(alphas, ddof=1))
    assert 0.5 < scatter / float(np.mean(stds)) < 2.0


# -- the Jacobian -----------------------------------------------------------------


# -- results ----------------------------------------------------------------------


def test_result_json_round_trip_and_profile() -> None:
    cam = virtual_camera(1)
    fit = calibrate(cam.views(0.2, np.random.default_rng(1)), cam.image_size, "piecewise")
    assert isinstance(fit, CalibrationResult)
    text = json.dumps(fit.to_dict(), allow_nan=False)
    back = CalibrationResult.from_dict(json.loads(text))
    assert back.model.params == fit.model.params and back.r2 == fit.r2
    assert back.intrinsics == fit.intrinsics
    assert back.J == fit.J and back.N == fit.N and back.std == fit.std
    np.testing.assert_array_equal(back.residuals, fit.residuals)
    d = fit.to_dict()
    for key in ("model", "params", "intrinsics", "J", "rms", "N", "p", "gaic", "gmdl", "r2"):
        assert key in d
    assert set(d["intrinsics"]) == {"alpha", "gamma", "beta", "u0", "v0"}
    profile = Profile.from_json(fit.to_profile().to_json())
    assert profile.model.params == fit.model.params
    assert profile.quality["rms"] == pytest.approx(fit.rms)
    assert set(profile.quality["per_view_rms"]) == {v.name for v in fit.views}
    assert profile.quality["monotonic"] is True


def test_model_comparison_round_trip() -> None:
    cam = virtual_camera(2)
    result = calibrate(cam.views(0.25, np.random.default_rng(2)), cam.image_size, "auto")
    assert isinstance(result, ModelComparison)
    assert set(result.fits) == set(ALL_FITS)
    back = ModelComparison.from_dict(json.loads(json.dumps(result.to_dict())))
    assert back.selection == result.selection
    assert back.best.J == result.best.J
    assert MODELS[result.best.model.id].closed_form_inverse


def test_progress_reports_every_fit() -> None:
    cam = virtual_camera(1)
    seen: list[tuple[str, float]] = []
    calibrate(cam.views(), cam.image_size, "all", progress=lambda s, f: seen.append((s, f)))
    stages = [s for s, _ in seen]
    for key in ALL_FITS:
        assert f"fit {key}" in stages
    assert seen[-1][1] == 1.0


# -- bad input --------------------------------------------------------------------


def test_rejects_fewer_than_three_views() -> None:
    cam = virtual_camera(1)
    with pytest.raises(CalibrationError, match="at least 3 views"):
        calibrate(cam.views()[:2], cam.image_size, "r2r4")


def test_rejects_boards_parallel_to_the_image_plane() -> None:
    cam = virtual_camera(1)
    obj = cam.object_points
    views = []
    for i, z in enumerate((25.0, 28.0, 31.0, 35.0)):
        pix = 200.0 * (obj[:, :2] - 10.0 + i) / z + 110.0  # fronto-parallel, no distortion
        views.append(View(f"flat{i}", obj, pix))
    with pytest.raises(CalibrationError, match="degenerate"):
        calibrate(views, cam.image_size, "r2r4")


def test_rejects_too_few_or_collinear_points() -> None:
    cam = virtual_camera(1)
    views = cam.views()
    few = View("few", views[0].object_points[:3], views[0].image_points[:3])
    with pytest.raises(CalibrationError, match="few"):
        calibrate([few, *views[1:]], cam.image_size, "r2r4")
    line = View("line", views[0].object_points[:16], views[0].image_points[:16])  # one row
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate([line, *views[1:]], cam.image_size, "r2r4")


def test_rejects_malformed_views() -> None:
    cam = virtual_camera(1)
    views = cam.views()
    lifted = views[0].object_points + np.array([0.0, 0.0, 1.0])
    with pytest.raises(InvalidInputError, match="planar"):
        calibrate([View("z", lifted, views[0].image_points), *views[1:]], cam.image_size)
    with pytest.raises(InvalidInputError, match="object points but"):
        calibrate(
            [View("n", views[0].object_points, views[0].image_points[:-1]), *views[1:]],
            cam.image_size,
        )
    with pytest.raises(InvalidInputError, match="image_size"):
        calibrate(views, (0, 480))
    with pytest.raises(InvalidInputError, match="image_size"):
        calibrate(views, (10**12, 480))
    with pytest.raises(UnknownModelError):
        calibrate(views, cam.image_size, "fisheye")


def test_non_monotonic_fit_fails_with_that_reason() -> None:
    folding = make_model("r2r4", {"k1": -1.2, "k2": 0.0})  # r f(r) peaks at r = 0.527
    assert folding_reason(folding, 0.5, "r2r4") is None
    assert "not monotonic" in str(folding_reason(folding, 0.6, "r2r4"))


def test_calibrate_images_skips_rejected_and_checks_sizes() -> None:
    truth = make_model("r2r4", {"k1": -0.12, "k2": 0.03})
    cam = chessboard_camera(truth, views=4)
    images = [(f"v{i}.png", im) for i, im in enumerate(render_chessboards(cam, (9, 6), 25.0))]
    blank = ("blank.png", np.full((480, 640), 200, np.uint8))
    board = ChessboardTarget((9, 6), 25.0)
    dets, fit = calibrate_images([*images, blank], board, "r2r4")
    assert isinstance(fit, CalibrationResult)
    assert [d.ok for d in dets] == [True, True, True, True, False]
    assert [v.name for v in fit.views] == [n for n, _ in images]
    assert fit.rms < 0.1
    assert fit.intrinsics.alpha == pytest.approx(560.0, rel=2e-3)
    assert radial_error(fit.model, truth, fit.r_points) < 2e-3
    with pytest.raises(InvalidInputError, match="different sizes"):
        calibrate_images([*images, ("small.png", np.zeros((240, 320), np.uint8))], board)
    with pytest.raises(CalibrationError, match=r"blank\.png"):
        calibrate_images([images[0], blank, blank], board)


def test_views_from_detections_skips_failures() -> None:
    corners = np.zeros((54, 2))
    dets = [Detection("a", (640, 480), corners), Detection("b", (640, 480), None, "not found")]
    c = Detection("c", (640, 480), corners[:6], None, np.arange(48, 54))
    views, size = views_from_detections([*dets, c, dets[0]], ChessboardTarget((9, 6), 2.0))
    assert size == (640, 480)
    assert [v.name for v in views] == ["a", "c", "a"]
    assert views[1].object_points[0].tolist() == [6.0, 10.0, 0.0]  # id 48: row 5, column 3
    assert views[0].object_points[1].tolist() == [2.0, 0.0, 0.0]


def test_rejects_bad_segment_counts() -> None:
    cam = virtual_camera(1)
    with pytest.raises(InvalidParameterError, match="segments"):
        calibrate(cam.views(), cam.image_size, "piecewise", segments=0)
    with pytest.raises(InvalidParameterError, match="segments"):
        calibrate(cam.views(), cam.image_size, "piecewise-99")
    with pytest.raises(InvalidParameterError, match="no segments"):
        calibrate(cam.views(), cam.image_size, "r2r4-3")


def test_calibrate_images_rejects_no_images() -> None:
    with pytest.raises(InvalidInputError, match="no images"):
        calibrate_images([], ChessboardTarget((9, 6), 25.0))
