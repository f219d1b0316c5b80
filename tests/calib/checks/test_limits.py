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

from calib.calibration import calibrate
from calib.calibration.results import ModelComparison
from calib.checks.diff import projection_diff
from calib.checks.uncertainty import (
    COVERS,
    MODEL_ERROR_UNMEASURED,
    candidate_profiles,
    model_error,
    uncertainty_grid,
)
from calib.models import make_model
from calib.profiles import Profile
from calib.report.context import make_context
from calib.report.trust_figures import model_disagreement, uncertainty_figure
from calib.simulate import chessboard_camera, virtual_camera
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


def test_model_error_is_the_largest_candidate_difference_per_pixel(comparison) -> None:  # type: ignore[no-untyped-def]
    # Reference: each candidate's projection_diff computed here, the largest per pixel of
    # the data region taken independently.
    chosen = comparison.best.to_profile()
    candidates = candidate_profiles(chosen, comparison)
    assert candidates and comparison.best.name not in candidates
    diffs = [projection_diff(chosen, p) for p in candidates.values()]
    stack = np.stack([np.where(d.covered, d.difference, np.nan) for d in diffs])
    envelope = np.fmax.reduce(stack, axis=0)
    values = envelope[np.isfinite(envelope)]
    error = model_error(chosen, candidates)
    assert error.median == pytest.approx(np.median(values), rel=1e-12)
    assert error.p95 == pytest.approx(np.percentile(values, 95), rel=1e-12)
    assert error.max == pytest.approx(values.max(), rel=1e-12)
    assert error.candidates[error.worst] == error.max
    d = error.to_dict()
    assert d["measured"] and d["method"] == "candidates" and "disagree" in d["text"]
    # a single fit has no candidates: not measured, and says so
    single = comparison.fits["r2r4"]
    none = model_error(single.to_profile(), candidate_profiles(single.to_profile(), single))
    assert not none.measured and none.text() == MODEL_ERROR_UNMEASURED
    assert none.to_dict()["text"] == "not measured (no candidate fits)"


def test_a_wrong_models_stated_error_is_of_the_order_of_its_true_error() -> None:
    # The simulator's strong r2r4 lens (k1 = -0.3, k2 = 0.1) at 0.1 px noise: r1r2 cannot
    # follow it. Reference: the true lens, through the same projection difference over the
    # chosen fit's data region (measured: r1r2 0.195 px stated against 0.186 px true; r2r4
    # 0.037 against 0.033 px, r1r2 being left out of its candidates since the data reject it).
    lens = make_model("r2r4", {"k1": -0.3, "k2": 0.1})
    cam = chessboard_camera(lens, views=12)
    comp = calibrate(cam.views(0.1, np.random.default_rng(2)), cam.image_size, "all")
    assert isinstance(comp, ModelComparison)
    truth = Profile(cam.intrinsics, cam.model, cam.image_size)
    for name in ("r1r2", "r2r4"):
        chosen = comp.fits[name].to_profile()
        candidates = candidate_profiles(chosen, comp)
        error = model_error(chosen, candidates)
        true_error = projection_diff(chosen, truth)
        true_max = true_error.stats(chosen.covariance.covers(true_error.pixels))["max"]  # type: ignore[union-attr]
        assert error.max is not None and true_max is not None
        assert true_max / 2 < error.max < 2 * true_max, (name, error.max, true_max)
        # r1r2 is no candidate of r2r4: the data reject it (GAIC 32 eps2 above the best)
        assert "r1r2" not in candidates and len(candidates) >= 4
