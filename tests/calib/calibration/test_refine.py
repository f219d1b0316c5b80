"""Tests of calib.calibration.refine: the Jacobian of eq. (5), its whitening, fix flags, weights."""

from __future__ import annotations

import numpy as np
import pytest

from calib.calibration.covariance import covariance
from calib.calibration.refine import Problem, Refinement, parse_fix, solve
from calib.errors import InvalidParameterError
from calib.models import make_model
from calib.simulate import virtual_camera
from calib.targets import View
from tests.support.refinement import gradient, polish, sparse_jacobian


@pytest.mark.parametrize(
    ("model_id", "options"),
    [
        ("r2r4", {}),
        ("r1r2", {}),
        ("opencv5", {}),
        ("piecewise", {"segments": 2}),
        ("piecewise", {"segments": 3}),
    ],
)
def test_jacobian_matches_finite_differences(model_id: str, options: dict) -> None:
    cam = virtual_camera(1)
    rng = np.random.default_rng(3)
    data = Problem.build(cam.views(0.3, rng), cam.image_size)
    problem = Refinement(data, model_id, options)
    params = {
        "r2r4": [-0.2, 0.15],
        "r1r2": [-0.05, -0.1],
        "opencv5": [-0.2, 0.1, 1e-3, -2e-3, 0.02],
        "piecewise": [0.97, -0.08, 0.92, 0.9][: 1 + options.get("segments", 2)],
    }[model_id]
    x = problem.pack(cam.intrinsics, np.array(params), cam.rvecs + 0.01, cam.tvecs + 0.1)
    analytic = sparse_jacobian(problem, x).toarray()
    numeric = np.empty_like(analytic)
    for j in range(len(x)):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = h
        numeric[:, j] = (problem.residuals(x + e) - problem.residuals(x - e)) / (2 * h)
    # Central differences are good to ~1e-7 relative here; the r2 columns of the
    # piecewise model (d r2 / d pose of the farthest point, analytic) are included in
    # both. Per column, relative to that column's largest entry: a 0.1 % error in
    # any one column fails.
    scale = np.abs(numeric).max(axis=0)
    assert np.all(scale > 0)
    assert np.max(np.abs(analytic - numeric) / scale) < 1e-5


@pytest.mark.parametrize("model_id", ["r2r4", "piecewise"])
@pytest.mark.parametrize("equal_views", [True, False])
def test_whitened_jacobian_is_jacobian_times_T(model_id: str, equal_views: bool) -> None:
    cam = virtual_camera(2)
    views = cam.views(0.2, np.random.default_rng(4))
    if not equal_views:  # views of different sizes take the per-view path
        views[1] = View("part", views[1].object_points[:200], views[1].image_points[:200])
    data = Problem.build(views, cam.image_size)
    problem = Refinement(data, model_id, {"segments": 2} if model_id == "piecewise" else {})
    dist = np.array([0.97, -0.1, 0.9]) if model_id == "piecewise" else np.array([-0.3, 0.1])
    x = problem.pack(cam.intrinsics, dist, cam.rvecs, cam.tvecs)
    white = problem.whitening(x)
    n = len(x)
    T = np.stack([white.x_from_z(e) for e in np.eye(n)], axis=1)  # x = T z is linear
    np.testing.assert_allclose(white.z_from_x(white.x_from_z(x)), x, atol=1e-9 * np.abs(x).max())
    expected = sparse_jacobian(problem, x).toarray() @ T
    np.testing.assert_allclose(
        sparse_jacobian(problem, x, white).toarray(), expected, atol=1e-9 * np.abs(expected).max()
    )
    # At the whitening point J^T J in z is the identity (r2's columns included).
    Jz = sparse_jacobian(problem, x, white).toarray()
    np.testing.assert_allclose(Jz.T @ Jz, np.eye(n), atol=1e-8)


def test_jacobian_is_sparse_and_linear_in_views() -> None:
    cam = virtual_camera(1)
    sizes = []
    for n_views in (3, 5):
        data = Problem.build(cam.views()[:n_views], cam.image_size)
        problem = Refinement(data, "piecewise", {"segments": 2})
        x = problem.pack(
            cam.intrinsics, np.array([1.0, 0.0, 1.0]), cam.rvecs[:n_views], cam.tvecs[:n_views]
        )
        jac = sparse_jacobian(problem, x)
        rows = jac.shape[0]
        # Per row: 5 intrinsics + 3 distortion + 6 own pose, plus (for the rows
        # outside the view holding r2) the 6 columns of that view's pose.
        assert jac.nnz <= rows * (5 + 3 + 6 + 6)
        sizes.append(jac.nnz / rows)
    assert sizes[0] == pytest.approx(sizes[1], rel=0.05)


@pytest.mark.parametrize("segments", [1, 2, 3, 5])
def test_r2_jacobian_matches_central_differences(segments: int) -> None:
    rng = np.random.default_rng(segments)
    params = np.r_[1.0, 0.0, np.ones(segments - 1)] + 0.05 * rng.normal(size=segments + 1)
    xy = rng.uniform(-0.7, 0.7, (200, 2))
    h = 1e-6

    def at(r2: float) -> np.ndarray:
        return make_model("piecewise", params, r2=r2, segments=segments).distort(xy)

    numeric = (at(0.8 + h) - at(0.8 - h)) / (2 * h)
    analytic = make_model("piecewise", params, r2=0.8, segments=segments).distort_r2_jacobian(xy)
    np.testing.assert_allclose(analytic, numeric, atol=1e-8 * np.abs(numeric).max())


def test_models_without_r2_refuse_its_jacobian() -> None:
    with pytest.raises(InvalidParameterError, match="no option r2"):
        make_model("r2r4").distort_r2_jacobian(np.zeros((1, 2)))


@pytest.mark.parametrize(
    "fix",
    [("skew",), ("aspect",), ("principal-point",), ("skew", "aspect", "principal-point")],
)
def test_fixed_parameters_stay_fixed_and_jacobian_matches(fix: tuple[str, ...]) -> None:
    cam = virtual_camera(1)
    data = Problem.build(cam.views(0.3, np.random.default_rng(5)), cam.image_size)
    problem = Refinement(data, "piecewise", {"segments": 2}, parse_fix(fix))
    held = {"skew": 1, "aspect": 1, "principal-point": 2}
    assert problem.n_global == 5 + 3 - sum(held[f] for f in fix)
    x = problem.pack(cam.intrinsics, np.array([0.97, -0.08, 0.92]), cam.rvecs, cam.tvecs)
    analytic = sparse_jacobian(problem, x).toarray()
    numeric = np.empty_like(analytic)
    for j in range(len(x)):
        e = np.zeros_like(x)
        e[j] = 1e-6 * max(1.0, abs(x[j]))
        numeric[:, j] = (problem.residuals(x + e) - problem.residuals(x - e)) / (2 * e[j])
    scale = np.abs(numeric).max(axis=0)
    assert np.max(np.abs(analytic - numeric) / scale) < 1e-5
    sol = solve(problem, x)
    a, g, b, u0, v0 = problem.full_globals(sol.x)[:5]
    w, h = cam.image_size
    if "skew" in fix:
        assert g == 0.0
    if "aspect" in fix:
        assert a == b
    if "principal-point" in fix:
        assert (u0, v0) == ((w - 1) / 2, (h - 1) / 2)
    cov = covariance(problem, sol.x, float(np.sum(problem.residuals(sol.x) ** 2)))
    std = cov.std
    zero = {"skew": ["gamma"], "aspect": [], "principal-point": ["u0", "v0"]}
    for name in (n for f in fix for n in zero[f]):
        assert std[name] == 0.0
    assert std["alpha"] > 0


def test_zero_weight_points_do_not_count() -> None:
    cam = virtual_camera(1)
    views = cam.views(0.2, np.random.default_rng(6))
    moved = views[0].image_points.copy()
    moved[:5] += 30.0  # gross errors, then weighted out
    views[0] = View(views[0].name, views[0].object_points, moved)
    data = Problem.build(views, cam.image_size)
    clean = Problem.build(cam.views(0.2, np.random.default_rng(6)), cam.image_size)
    inliers = np.ones(len(data.image_points), dtype=bool)
    inliers[:5] = False
    a = Refinement(data, "r2r4", {}, inliers=inliers)
    b = Refinement(clean, "r2r4", {}, inliers=inliers)
    x0 = a.pack(cam.intrinsics, np.array([-0.2, 0.2]), cam.rvecs, cam.tvecs)
    xa, xb = solve(a, x0).x, solve(b, x0).x
    np.testing.assert_allclose(xa, xb, rtol=1e-7, atol=1e-9)


def test_parse_fix_names_unknown_flags() -> None:
    assert parse_fix("skew, aspect") == {"skew", "aspect"}
    assert parse_fix(None) == frozenset()
    with pytest.raises(InvalidParameterError, match="unknown fix flag"):
        parse_fix("skew,focal")


@pytest.mark.parametrize("model_id", ["r2r4", "piecewise"])
def test_gradient_and_its_whitened_form_match_the_sparse_jacobian(model_id: str) -> None:
    cam = virtual_camera(2)
    data = Problem.build(cam.views(0.2, np.random.default_rng(8)), cam.image_size)
    inliers = np.ones(len(data.image_points), dtype=bool)
    inliers[::37] = False
    problem = Refinement(data, model_id, {"segments": 2} if model_id == "piecewise" else {})
    problem.set_inliers(inliers)
    dist = np.array([0.97, -0.1, 0.9]) if model_id == "piecewise" else np.array([-0.3, 0.1])
    x = problem.pack(cam.intrinsics, dist, cam.rvecs, cam.tvecs)
    r, g = gradient(problem, x)
    np.testing.assert_allclose(r, problem.residuals(x))
    expected = sparse_jacobian(problem, x).T @ r
    np.testing.assert_allclose(g, expected, atol=1e-10 * np.abs(expected).max())
    white = problem.whitening(x)
    expected_z = sparse_jacobian(problem, x, white).T @ r
    np.testing.assert_allclose(
        white.z_gradient(g), expected_z, atol=1e-9 * np.abs(expected_z).max()
    )


def test_polish_reaches_the_optimum_after_a_few_points_leave() -> None:
    cam = virtual_camera(1)
    data = Problem.build(cam.views(0.3, np.random.default_rng(9)), cam.image_size)
    problem = Refinement(data, "piecewise", {"segments": 2})
    x0 = problem.pack(cam.intrinsics, np.array([1.0, 0.0, 1.0]), cam.rvecs, cam.tvecs)
    x = solve(problem, x0).x
    inliers = np.ones(len(data.image_points), dtype=bool)
    inliers[[3, 100, 700]] = False
    problem.set_inliers(inliers)
    polished, steps, converged = polish(problem, x)
    reference = solve(problem, x).x
    assert converged and steps <= 8
    J = [float(np.sum(problem.residuals(v) ** 2)) for v in (polished, reference)]
    assert J[0] == pytest.approx(J[1], rel=1e-9)
    np.testing.assert_allclose(polished[:8], reference[:8], rtol=1e-6)


@pytest.mark.parametrize("equal_views", [True, False])
def test_camera_points_are_rotation_times_target_plus_translation(equal_views: bool) -> None:
    # Reference: cv2.Rodrigues per view and X_c = R X + t, and central differences
    # of that in the rotation vector (d X_c / d rvec).
    import cv2

    cam = virtual_camera(1)
    views = cam.views(0.2, np.random.default_rng(12))
    if not equal_views:
        views[2] = View("part", views[2].object_points[:77], views[2].image_points[:77])
    data = Problem.build(views, cam.image_size)
    problem = Refinement(data, "r2r4", {})
    x = problem.pack(cam.intrinsics, np.array([-0.2, 0.1]), cam.rvecs, cam.tvecs)
    points, d_rot = problem.camera_points(x)
    h = 1e-6
    for v, view in enumerate(views):
        rows = slice(data.starts[v], data.starts[v + 1])
        X, t = view.object_points, cam.tvecs[v]

        def at(r: np.ndarray, X: np.ndarray = X, t: np.ndarray = t) -> np.ndarray:
            return X @ cv2.Rodrigues(r)[0].T + t

        np.testing.assert_allclose(points[rows], at(cam.rvecs[v]), rtol=1e-14, atol=1e-12)
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            numeric = (at(cam.rvecs[v] + e) - at(cam.rvecs[v] - e)) / (2 * h)
            np.testing.assert_allclose(d_rot[rows, :, k], numeric, atol=1e-7 * np.abs(X).max())
