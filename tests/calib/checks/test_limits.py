"""What the projection uncertainty covers, and the model's own error beside it.

On the simulator (calib.simulate), camera 1 of model.md with its true r2r4 lens:
a comparison of every model on noisy views. References: the extrapolated mask is
checked against the coverage polygon evaluated here (a point-in-polygon test by
OpenCV, independent of ``ParameterCovariance.covers``); the model disagreement
against the true error of the chosen fit, measured by projecting the truth's own
rays (``calib.checks.diff.projection_diff`` of the fit against the true profile).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.calibration.results import ModelComparison
from calib.checks.diff import projection_diff
from calib.checks.uncertainty import COVERS, uncertainty_grid
from calib.profiles import Profile
from calib.report.context import make_context
from calib.report.trust_figures import model_disagreement, uncertainty_figure
from calib.simulate import virtual_camera
from tests.support.lenses import simulated_calibration


@pytest.fixture(scope="module")
def comparison() -> ModelComparison:
    result = simulated_calibration(1, 0.5, 4, "all")
    assert isinstance(result, ModelComparison)
    return result


def test_uncertainty_says_what_it_covers_and_marks_the_extrapolated(comparison) -> None:  # type: ignore[no-untyped-def]
    profile = comparison.best.to_profile()
    grid = uncertainty_grid(profile, (12, 10))
    d = grid.to_dict()
    assert d["covers"] == COVERS and COVERS.startswith("noise only")
    hull = profile.covariance.coverage.astype(np.float32)  # type: ignore[union-attr]
    inside = np.array(
        [cv2.pointPolygonTest(hull, (float(u), float(v)), False) >= 0 for u, v in d["pixels"]]
    )
    finite = np.array([s is not None for s in d["sigma"]])
    assert np.array_equal(np.array(d["extrapolated"]), finite & ~inside)
    assert any(d["extrapolated"]) and not all(d["extrapolated"])


def test_model_error_is_shown_beside_the_noise_uncertainty(comparison) -> None:  # type: ignore[no-untyped-def]
    cam = virtual_camera(1)
    chosen = comparison.best.to_profile()
    ctx = make_context(chosen, comparison, None, None, "", None)
    name, worst = model_disagreement(ctx)  # type: ignore[misc]
    assert name in comparison.fits and name != comparison.best.name
    # the named fit's difference from the chosen one, computed directly, is the figure
    other = projection_diff(chosen, comparison.fits[name].to_profile())
    assert worst == pytest.approx(other.stats(other.covered)["max"], rel=1e-9)
    # and the chosen fit's true error (against the truth, same measure) is of that order:
    # the disagreement of the candidates is a measurable stand-in for the model error
    truth = Profile(cam.intrinsics, cam.model, cam.image_size)
    true_error = projection_diff(chosen, truth)
    region = chosen.covariance.covers(true_error.pixels)  # type: ignore[union-attr]
    true_max = true_error.stats(region)["max"]
    assert true_max is not None and true_max < 3 * worst
    figure = uncertainty_figure(ctx)
    assert figure is not None and "noise only" in figure.caption
    assert "disagree by up to" in figure.caption and name in figure.caption
