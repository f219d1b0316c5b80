"""Projection uncertainty against Monte Carlo over repeated noisy calibrations.

The independent computation: calibrate the same virtual camera many times with
fresh noise, remove each fit's best rotation against the truth (scipy's
``Rotation.align_vectors`` on the unit rays of a pixel grid over the data) and
take the spread of where the truth's rays land through each fit; its
worst-direction 1 sigma is what :func:`projection_uncertainty` predicts from a
single calibration's covariance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.calibration import CalibrationResult, calibrate
from calib.camera import Intrinsics, resized_pixels
from calib.checks.uncertainty import fit_points, projection_uncertainty, uncertainty_grid
from calib.errors import InvalidInputError
from calib.models import LensModel
from calib.points import project_points
from calib.profiles import Profile, from_opencv_yaml, to_opencv_yaml
from calib.simulate import virtual_camera

NAMES = ("alpha", "gamma", "beta", "u0", "v0", "f1", "d1", "f2")


def _rays(K: Intrinsics, model: LensModel, pixels: np.ndarray) -> np.ndarray:
    xy, ok = model.undistort(K.normalized_from_pixels(pixels))
    assert ok.all()
    w = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def _fits(model: str, trials: int, seed: int) -> list[CalibrationResult]:
    cam = virtual_camera(1)
    rng = np.random.default_rng(seed)
    fits = []
    for _ in range(trials):
        fit = calibrate(cam.views(cam.noise, rng), cam.image_size, model)
        assert isinstance(fit, CalibrationResult)
        fits.append(fit)
    return fits


# Trials: the relative standard error of a standard deviation from n samples is
# about 1 / sqrt(2 n) (11 % for 40); the acceptance band is 0.8-1.25.
@pytest.mark.parametrize(("model", "trials"), [("r2r4", 40), ("piecewise", 30)])
def test_matches_monte_carlo_spread(model: str, trials: int) -> None:
    cam = virtual_camera(1)
    fits = _fits(model, trials, seed=7)
    coverage = fits[0].to_profile().covariance
    assert coverage is not None
    fit_px = fit_points(coverage, 24)  # where the rotation is fitted (the data region)
    query = fit_points(coverage, 10)  # pixels the data covers
    v_true_fit = _rays(cam.intrinsics, cam.model, fit_px)
    landed, predicted = [], []
    for fit in fits:
        p = fit.to_profile()
        R, _ = Rotation.align_vectors(v_true_fit, _rays(p.intrinsics, p.model, fit_px))
        rays = R.apply(_rays(p.intrinsics, p.model, query))
        landed.append(project_points(rays, np.zeros(3), np.zeros(3), cam.intrinsics, cam.model))
        predicted.append(projection_uncertainty(p, query))
    d = np.array(landed) - np.mean(landed, axis=0)
    spread = np.einsum("tni,tnj->nij", d, d) / (trials - 1)
    mc = np.sqrt(np.linalg.eigvalsh(spread)[:, -1])
    ratio = np.median(np.array(predicted), axis=0) / mc
    assert 0.8 <= float(np.median(ratio)) <= 1.25, (np.median(ratio), ratio.min(), ratio.max())
    # and no pixel of the data region is off by a factor of 2
    assert ratio.min() > 0.5 and ratio.max() < 2.0


@pytest.fixture(scope="module")
def fit() -> CalibrationResult:
    cam = virtual_camera(1)
    result = calibrate(cam.views(cam.noise, np.random.default_rng(3)), cam.image_size, "piecewise")
    assert isinstance(result, CalibrationResult)
    return result


def test_profile_round_trip_keeps_covariance(fit: CalibrationResult) -> None:
    profile = fit.to_profile()
    back = Profile.from_json(profile.to_json())
    assert back.covariance is not None and profile.covariance is not None
    assert back.covariance.parameters == (*NAMES, "r2")
    np.testing.assert_allclose(back.covariance.matrix, profile.covariance.matrix, rtol=1e-15)
    px = [[20.0, 30.0], [110.0, 120.0]]
    np.testing.assert_allclose(
        projection_uncertainty(back, px), projection_uncertainty(profile, px)
    )
    # The stored sigma is the residual std per coordinate: sqrt(J / (2N - n_params)).
    dof = 2 * fit.N - (5 + 3 + 6 * len(fit.views))
    assert profile.covariance.sigma_px == pytest.approx(math.sqrt(fit.J / dof), rel=1e-12)
    # The diagonal agrees with the standard deviations the result reports.
    for i, name in enumerate(profile.covariance.parameters[:-1]):
        assert math.sqrt(profile.covariance.matrix[i, i]) == pytest.approx(fit.std[name], rel=1e-9)


def test_profile_without_covariance_reads_but_refuses_uncertainty(fit: CalibrationResult) -> None:
    data = fit.to_profile().to_dict()
    del data["covariance"]  # a profile written before covariances were stored
    old = Profile.from_dict(data)
    assert old.covariance is None
    with pytest.raises(InvalidInputError, match="no parameter covariance"):
        projection_uncertainty(old, [[10.0, 10.0]])
    r2r4 = calibrate(virtual_camera(1).views(), (224, 256), "r2r4")
    assert isinstance(r2r4, CalibrationResult)
    yaml_profile = from_opencv_yaml(to_opencv_yaml(r2r4.to_profile()))
    with pytest.raises(InvalidInputError, match="recalibrate"):
        uncertainty_grid(yaml_profile, (4, 4))


def test_rejects_malformed_covariance(fit: CalibrationResult) -> None:
    data = fit.to_profile().to_dict()
    data["covariance"]["matrix"] = [[1.0]]
    with pytest.raises(InvalidInputError, match="covariance matrix"):
        Profile.from_dict(data)
    data = fit.to_profile().to_dict()
    data["covariance"]["parameters"] = [*reversed(NAMES), "r2"]
    with pytest.raises(InvalidInputError, match="does not match"):
        projection_uncertainty(Profile.from_dict(data), [[1.0, 1.0]])


def test_grid_is_larger_outside_the_data_and_scales_with_size(fit: CalibrationResult) -> None:
    profile = fit.to_profile()
    g = uncertainty_grid(profile, (15, 17))
    inside = g.sigma[g.covered]
    outside = g.sigma[~g.covered & np.isfinite(g.sigma)]
    assert g.covered.any() and (~g.covered).any()
    assert np.median(outside) > np.median(inside)
    # Twice the image size: the same rays, every pixel distance doubled.
    doubled = projection_uncertainty(profile, resized_pixels(g.pixels, (2.0, 2.0)), (448, 512))
    np.testing.assert_allclose(doubled, 2.0 * g.sigma, rtol=1e-9)
    d = g.to_dict()
    assert d["grid"] == [15, 17] and len(d["sigma"]) == 15 * 17 == len(d["pixels"])


def test_noise_free_calibration_has_near_zero_uncertainty() -> None:
    cam = virtual_camera(1)
    exact = calibrate(cam.views(), cam.image_size, "r2r4")
    assert isinstance(exact, CalibrationResult)
    assert np.nanmax(uncertainty_grid(exact.to_profile(), (8, 8)).sigma) < 1e-6


def test_coverage_is_the_hull_of_the_inliers() -> None:
    """A corner the robust refinement rejects is not data: it does not widen the region
    the uncertainty's rotation is fitted over (or the diff's)."""
    cam = virtual_camera(1)
    views = cam.views(0.5, np.random.default_rng(5))
    moved = views[0].image_points.copy()
    moved[0] = (2.0, 2.0)  # a gross outlier in the image corner, beyond every other corner
    views[0] = type(views[0])(views[0].name, views[0].object_points, moved)
    fit = calibrate(views, cam.image_size, "r2r4")
    assert isinstance(fit, CalibrationResult) and fit.outlier is not None
    assert fit.outlier.sum() >= 1
    cov = fit.to_profile().covariance
    assert cov is not None
    assert not cov.covers(moved[:1])[0]
    inliers = np.concatenate([v.image_points for v in views])[~fit.outlier]
    assert cov.covers(inliers + 0.0).mean() > 0.99  # edges: float32 hull rounding
