"""Tests of calib.calibration.schur: the arrow-shaped normal equations, their Schur-complement
solve, and Levenberg-Marquardt against scipy's least_squares on the same problems."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from calib.calibration.covariance import covariance
from calib.calibration.refine import Problem, Refinement, solve
from calib.calibration.schur import DAMPING_WARM
from calib.profiles.profile import INTRINSIC_NAMES
from calib.simulate import virtual_camera
from calib.targets import View
from tests.support.refinement import sparse_jacobian

MODELS = [("r2r4", {}), ("piecewise", {"segments": 2}), ("piecewise", {"segments": 3})]


def _problem(
    model_id: str, options: dict, equal_views: bool = True, seed: int = 4
) -> tuple[Refinement, np.ndarray]:
    """Virtual camera 2 (model.md section 7), 0.25 px noise; x a little off the truth."""
    cam = virtual_camera(2)
    views = cam.views(0.25, np.random.default_rng(seed))
    if not equal_views:  # views of different sizes take the per-view path
        views[1] = View("part", views[1].object_points[:200], views[1].image_points[:200])
    data = Problem.build(views, cam.image_size)
    problem = Refinement(data, model_id, options)
    dist = {
        "r2r4": [-0.3, 0.1],
        "piecewise": [0.97, -0.1, 0.9, 0.85][: 1 + options.get("segments", 2)],
    }[model_id]
    x = problem.pack(cam.intrinsics, np.array(dist), cam.rvecs + 0.01, cam.tvecs + 0.1)
    return problem, x


@pytest.mark.parametrize(("model_id", "options"), MODELS)
@pytest.mark.parametrize("equal_views", [True, False])
def test_normal_equations_are_those_of_the_sparse_jacobian(
    model_id: str, options: dict, equal_views: bool
) -> None:
    # Reference: J^T J and J^T r from the sparse Jacobian (checked against finite
    # differences in test_refine), some points weighted out.
    problem, x = _problem(model_id, options, equal_views)
    inliers = np.ones(len(problem.data.image_points), dtype=bool)
    inliers[::29] = False
    problem.set_inliers(inliers)
    n = len(x)
    eq = problem.normal_equations(x)
    J = sparse_jacobian(problem, x).toarray()
    r = problem.residuals(x)
    H = J.T @ J
    np.testing.assert_allclose(eq.dense(n), H, atol=1e-10 * np.abs(H).max())
    np.testing.assert_allclose(eq.gradient(n), J.T @ r, atol=1e-10 * np.abs(J.T @ r).max())
    assert eq.cost == pytest.approx(0.5 * float(r @ r), rel=1e-14)
    # The piecewise model's r2 makes every residual depend on one view's pose:
    # that pose is in the shared block instead of its own.
    assert eq.own.all() == (model_id == "r2r4")


@pytest.mark.parametrize(("model_id", "options"), MODELS)
@pytest.mark.parametrize("equal_views", [True, False])
def test_schur_step_equals_a_dense_solve(model_id: str, options: dict, equal_views: bool) -> None:
    problem, x = _problem(model_id, options, equal_views)
    n = len(x)
    eq = problem.normal_equations(x)
    H, g = eq.dense(n), eq.gradient(n)
    rng = np.random.default_rng(1)
    for relative in (0.0, 1e-6, 1e-2, 10.0):
        damping = relative * np.diag(H) * rng.uniform(0.5, 2.0, n)
        expected = np.linalg.solve(H + np.diag(damping), -g)
        np.testing.assert_allclose(
            eq.step(damping, n), expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max()
        )


@pytest.mark.parametrize(("model_id", "options"), MODELS)
def test_reaches_the_optimum_of_scipy_least_squares(model_id: str, options: dict) -> None:
    # Reference: scipy's MINPACK Levenberg-Marquardt on the dense Jacobian, run to
    # machine-level tolerances from the same start.
    problem, x0 = _problem(model_id, options, seed=7)
    reference = scipy.optimize.least_squares(
        problem.residuals,
        x0,
        jac=lambda x: sparse_jacobian(problem, x).toarray(),
        method="lm",
        ftol=1e-15,
        xtol=1e-15,
        gtol=1e-15,
        max_nfev=2000,
    )
    sol = solve(problem, x0)
    assert sol.success and sol.status in (1, 2, 3, 4)
    assert sol.nfev < reference.nfev
    # J to the solver's ftol (1e-10 relative); the shared parameters to a
    # thousandth of their standard deviations.
    assert sol.cost == pytest.approx(reference.cost, rel=1e-9)
    assert sol.cost >= reference.cost * (1 - 1e-12)
    std = covariance(problem, reference.x, 2 * reference.cost).std
    names = [*INTRINSIC_NAMES, *problem.cls.param_names_for(**options)]
    full, full_ref = problem.full_globals(sol.x), problem.full_globals(reference.x)
    for name, a, b in zip(names, full, full_ref, strict=True):
        assert abs(a - b) < 1e-3 * std[name], name
    np.testing.assert_allclose(sol.fun, problem.residuals(sol.x))
    assert sol.cost == pytest.approx(0.5 * float(sol.fun @ sol.fun), rel=1e-14)


def test_warm_start_at_the_optimum_stops_at_once() -> None:
    problem, x0 = _problem("piecewise", {"segments": 2})
    first = solve(problem, x0)
    again = solve(problem, first.x, damping=DAMPING_WARM)
    assert again.success and again.nfev <= 3
    # at most the last bit of the first run's ftol is left to gain
    assert first.cost * (1 - 1e-9) <= again.cost <= first.cost
    np.testing.assert_allclose(again.x, first.x, rtol=1e-6)


def test_runs_out_of_evaluations_unconverged() -> None:
    problem, x0 = _problem("piecewise", {"segments": 2})
    sol = solve(problem, x0, max_nfev=2)
    assert not sol.success and sol.status == 0 and sol.nfev == 2
    assert "maximum number of function evaluations" in sol.message
    # still the better of the points it tried
    assert sol.cost <= 0.5 * float(np.sum(problem.residuals(x0) ** 2))
