"""project_points / undistort_points against OpenCV, and the iterative inverse's honesty."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from calib import (
    Intrinsics,
    distort_points,
    make_model,
    project_points,
    undistort_points,
    undistort_points_to_rays,
)
from calib.errors import InvalidParameterError, ShapeError
from calib.models.iterative import invert_distortion
from calib.points import invalid_points_message
from tests.support.lenses import HD, HD_SIZE, SAMPLES

OPENCV_MODELS = ["r2r4", "opencv5"]
TIGHT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-14)


def opencv_dist(model_id: str) -> np.ndarray:
    p = SAMPLES[model_id][0]
    if model_id == "r2r4":
        return np.array([p["k1"], p["k2"], 0.0, 0.0, 0.0])
    return np.array([p["k1"], p["k2"], p["p1"], p["p2"], p["k3"]])


def image_grid(step: int = 40) -> np.ndarray:
    w, h = HD_SIZE
    u, v = np.meshgrid(np.arange(0, w, step, dtype=float), np.arange(0, h, step, dtype=float))
    grid = np.stack([u, v], axis=-1).reshape(-1, 2)
    corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], dtype=float)
    return np.concatenate([grid, corners])


@pytest.mark.parametrize("model_id", OPENCV_MODELS)
def test_matches_opencv_project_points(model_id: str) -> None:
    rng = np.random.default_rng(3)
    obj = np.concatenate([rng.uniform(-1, 1, (300, 2)), np.zeros((300, 1))], axis=1)
    rvec = np.array([0.2, -0.3, 0.1])
    tvec = np.array([0.1, -0.05, 1.2])
    model = make_model(model_id, SAMPLES[model_id][0])
    ours = project_points(obj, rvec, tvec, HD, model)
    ref, _ = cv2.projectPoints(obj, rvec, tvec, HD.K, opencv_dist(model_id))
    assert np.abs(ours - ref.reshape(-1, 2)).max() <= 1e-9


@pytest.mark.parametrize("model_id", OPENCV_MODELS)
@pytest.mark.parametrize("with_rp", [False, True])
def test_matches_opencv_undistort_points_tight(model_id: str, with_rp: bool) -> None:
    model = make_model(model_id, SAMPLES[model_id][0])
    pix = image_grid()
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0] if with_rp else None
    P = np.array([[800.0, 0, 950], [0, 810.0, 530], [0, 0, 1]]) if with_rp else HD.K
    ours = undistort_points(pix, HD, model, R=R, P=P)
    ref = cv2.undistortPoints(
        pix.reshape(-1, 1, 2), HD.K, opencv_dist(model_id), None, R, P, TIGHT
    ).reshape(-1, 2)
    assert np.abs(ours - ref).max() <= 1e-9


def test_normalized_output_without_p() -> None:
    model = make_model("r2r4", SAMPLES["r2r4"][0])
    pix = image_grid(120)
    ours = undistort_points(pix, HD, model)
    ref = cv2.undistortPoints(
        pix.reshape(-1, 1, 2), HD.K, opencv_dist("r2r4"), None, None, None, TIGHT
    ).reshape(-1, 2)
    assert np.abs(ours - ref).max() <= 1e-12


def test_strong_lens_exact_where_opencv_default_is_off_by_tens_of_pixels() -> None:
    """model.md section 3: k = (-0.45, 0.25), fx = 1000, 1920x1080.

    The reference is the forward model itself: pixels are produced by
    distorting a known undistorted grid, so the exact answer is that grid.
    """
    model = make_model("r2r4", {"k1": -0.45, "k2": 0.25})
    w, h = HD_SIZE
    pix_true_und = image_grid(60)
    # Undistorted points chosen so that their distorted images cover the frame.
    xy = HD.normalized_from_pixels(pix_true_und) * 1.25
    pix = HD.pixels_from_normalized(model.distort(xy))
    inside = (pix[:, 0] >= 0) & (pix[:, 0] < w) & (pix[:, 1] >= 0) & (pix[:, 1] < h)
    pix, xy = pix[inside], xy[inside]
    exact = HD.pixels_from_normalized(xy)
    ours = undistort_points(pix, HD, model, P=HD.K)
    assert np.abs(ours - exact).max() <= 1e-9
    default = cv2.undistortPoints(
        pix.reshape(-1, 1, 2), HD.K, np.array([-0.45, 0.25, 0, 0, 0]), P=HD.K
    )
    assert np.abs(default.reshape(-1, 2) - exact).max() > 10.0


def test_iterative_inverse_reports_non_convergence() -> None:
    """r f(r) = r - 0.5 r^3 peaks at r_d = 0.544: beyond it there is no pre-image."""
    model = make_model("r2r4", {"k1": -0.5, "k2": 0.0})
    xy_d = np.array([[0.3, 0.0], [0.6, 0.0], [0.0, 0.7], [0.5, 0.1]])
    xy, ok = model.undistort(xy_d)
    assert ok.tolist() == [True, False, False, True]
    assert np.isnan(xy[~ok]).all()
    np.testing.assert_allclose(model.distort(xy[ok]), xy_d[ok], atol=1e-14)
    # The raw solver either fails there or lands on a root past the fold
    # (r > valid radius), which undistort then refuses.
    raw, converged = invert_distortion(model, xy_d)
    beyond = np.hypot(raw[:, 0], raw[:, 1]) > model.valid_radius()
    assert all(not converged[i] or beyond[i] for i in (1, 2))


def test_iterative_inverse_respects_iteration_cap() -> None:
    model = make_model("r2r4", {"k1": -0.45, "k2": 0.25})
    xy_d = np.array([[0.9, 0.5]])
    _, ok1 = invert_distortion(model, xy_d, max_iter=1)
    xy, ok = invert_distortion(model, xy_d)
    assert not ok1[0] and ok[0]
    np.testing.assert_allclose(model.distort(xy), xy_d, atol=1e-14)


def test_skew_is_part_of_the_pixel_mapping() -> None:
    """Independent computation: A @ [x_d, y_d, 1] with the full matrix, skew included."""
    K = Intrinsics(832.5, 0.2045, 832.53, 303.959, 206.585)
    xy = np.random.default_rng(0).uniform(-0.4, 0.4, (100, 2))
    pix = K.pixels_from_normalized(xy)
    ref = (np.concatenate([xy, np.ones((100, 1))], axis=1) @ K.K.T)[:, :2]
    np.testing.assert_allclose(pix, ref, atol=1e-12)
    np.testing.assert_allclose(K.normalized_from_pixels(pix), xy, atol=1e-15)
    assert Intrinsics.from_matrix(K.K) == K


@pytest.mark.parametrize(
    "kwargs",
    [
        {"alpha": 0.0},
        {"beta": -1.0},
        {"u0": float("nan")},
        {"gamma": float("inf")},
    ],
)
def test_intrinsics_reject_bad_values(kwargs: dict[str, float]) -> None:
    base = {"alpha": 1000.0, "gamma": 0.0, "beta": 1000.0, "u0": 1.0, "v0": 1.0, **kwargs}
    with pytest.raises(InvalidParameterError, match=next(iter(kwargs))):
        Intrinsics(**base)


def test_bad_shapes_are_named() -> None:
    model = make_model("r1r2", [0.0, 0.0])
    with pytest.raises(ShapeError, match="object_points"):
        project_points(np.zeros((4, 2)), np.zeros(3), np.zeros(3), HD, model)
    with pytest.raises(ShapeError, match="rvec"):
        project_points(np.zeros((4, 3)), np.zeros(4), np.zeros(3), HD, model)
    with pytest.raises(ShapeError, match="tvec"):
        project_points(np.zeros((4, 3)), np.zeros(3), np.zeros(2), HD, model)
    with pytest.raises(ShapeError, match="pixels"):
        undistort_points(np.zeros((4, 3)), HD, model)
    with pytest.raises(ShapeError, match="P must"):
        undistort_points(np.zeros((4, 2)), HD, model, P=np.eye(2))


@pytest.mark.parametrize("model_id", sorted(SAMPLES))
def test_distort_points_inverts_undistort_points(model_id: str) -> None:
    model = make_model(model_id, SAMPLES[model_id][0], **SAMPLES[model_id][1])
    pix = image_grid(80)
    ideal = undistort_points(pix, HD, model, P=HD.K)
    np.testing.assert_allclose(distort_points(ideal, HD, model, P=HD.K), pix, atol=1e-9)
    normalized = undistort_points(pix, HD, model)
    np.testing.assert_allclose(distort_points(normalized, HD, model), pix, atol=1e-9)


def test_distort_points_refuses_points_beyond_the_valid_radius() -> None:
    model = make_model("r2r4", {"k1": -0.5, "k2": 0.0})  # folds at r = sqrt(2/3)
    out = distort_points(np.array([[0.5, 0.0], [0.9, 0.0]]), HD, model)
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()


def test_iterative_inverse_converges_near_the_fold() -> None:
    """Found by the maps property test: 2.3e-5 below the fold's r_d, Newton reaches a
    residual of one ulp, while its step (an ulp over the small slope) stays above
    1e-14; such a point has converged and must not be reported as failed."""
    model = make_model("r2r4", {"k1": -0.4228107260211821, "k2": 0.0})
    r_valid = model.valid_radius()
    rd_valid = r_valid * float(model.radial_function(r_valid))
    # The failing pixel (5, 44) of the maps test's camera (130, 128, 80.3, 59.6).
    xy_d = np.array([[(5.0 - 80.3) / 130.0, (44.0 - 59.6) / 128.0]])
    assert np.hypot(*xy_d[0]) < rd_valid
    xy, ok = model.undistort(xy_d)
    assert ok.all()
    np.testing.assert_allclose(model.distort(xy), xy_d, atol=1e-15)
    assert (np.hypot(xy[:, 0], xy[:, 1]) <= r_valid).all()


# -- wide-angle (angular) lenses -------------------------------------------------------

#: A fisheye camera whose image reaches about 120 degrees off axis at its corners.
K_FISHEYE = Intrinsics(200.0, 0.0, 200.0, 319.5, 239.5)
KB_WIDE = {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 0.00002}
PT_WIDE = ({"f1": 0.98, "d1": -0.03, "f2": 0.95, "f3": 0.92}, {"theta2": 2.2})


def _angular(model_id: str):  # type: ignore[no-untyped-def]
    if model_id == "kannala-brandt":
        return make_model(model_id, KB_WIDE)
    return make_model(model_id, PT_WIDE[0], **PT_WIDE[1])


def _fisheye_grid() -> np.ndarray:
    u, v = np.meshgrid(np.linspace(0, 639, 81), np.linspace(0, 479, 61))
    return np.stack([u, v], axis=-1).reshape(-1, 2)


@pytest.mark.parametrize("model_id", ["kannala-brandt", "piecewise-theta"])
def test_angular_points_mask_rays_at_or_beyond_90_degrees(model_id: str) -> None:
    # The reference angle of each pixel: theta solving theta h(theta) = r_d by
    # bisection on the forward model (independent of either inverse).
    model = _angular(model_id)
    pix = _fisheye_grid()
    rd = np.hypot(*K_FISHEYE.normalized_from_pixels(pix).T)
    lo, hi = np.zeros_like(rd), np.full_like(rd, 2.5)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        below = model.distorted_radius(mid) < rd
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    theta = 0.5 * (lo + hi)
    assert (theta > np.pi / 2).sum() > 100 and (theta < 1.4).sum() > 1000
    out = undistort_points(pix, K_FISHEYE, model, P=K_FISHEYE.K)
    finite = np.isfinite(out).all(axis=1)
    clear = np.abs(theta - np.pi / 2) > 1e-9
    np.testing.assert_array_equal(finite[clear], (theta < np.pi / 2)[clear])
    # the valid ones go back to their pixels through the forward model
    back = distort_points(out[finite], K_FISHEYE, model, P=K_FISHEYE.K)
    np.testing.assert_allclose(back, pix[finite], atol=1e-6)
    # and the rays cover the whole field, at the reference angle
    rays = undistort_points_to_rays(pix, K_FISHEYE, model)
    assert np.isfinite(rays).all()
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.arccos(np.clip(rays[:, 2], -1, 1)), theta, atol=1e-7)
    message = invalid_points_message(pix, K_FISHEYE, model, finite, rays=False)
    assert message is not None and f"{(~finite).sum()} of {len(pix)}" in message
    assert "beyond 90 degrees" in message


def test_angular_points_beyond_the_valid_angle_are_masked_not_folded() -> None:
    # theta h(theta) of this piecewise-theta lens turns over at valid_angle();
    # pixels beyond its largest distorted radius have no pre-image at all.
    model = make_model(
        "piecewise-theta", {"f1": 0.9, "d1": -0.3, "f2": 0.6, "f3": 0.35}, theta2=1.8
    )
    theta_max = model.valid_angle()
    assert theta_max < 1.8
    rd_max = float(model.distorted_radius(theta_max))
    r = np.linspace(0.0, 1.5 * rd_max, 301)
    pix = K_FISHEYE.pixels_from_normalized(np.stack([r, np.zeros_like(r)], axis=-1))
    rays = undistort_points_to_rays(pix, K_FISHEYE, model)
    ok = np.isfinite(rays).all(axis=1)
    clear = np.abs(r - rd_max) > 1e-9 * rd_max  # the fold itself may fall either way
    np.testing.assert_array_equal(ok[clear], (r <= rd_max)[clear])
    angle = np.arccos(rays[ok, 2])
    assert angle.max() <= theta_max + 1e-12
    assert np.all(np.diff(angle) > 0)  # never folded back
    message = invalid_points_message(pix, K_FISHEYE, model, ok, rays=True)
    assert message is not None and f"{math.degrees(theta_max):.4g} degrees" in message


def test_kannala_brandt_rays_match_opencv_fisheye_undistort_points() -> None:
    # Reference: cv2.fisheye.undistortPoints with tight criteria, normalised
    # (x, y, 1), where the field is below 90 degrees (OpenCV's output is perspective).
    model = _angular("kannala-brandt")
    pix = _fisheye_grid()
    rays = undistort_points_to_rays(pix, K_FISHEYE, model)
    front = rays[:, 2] > 0.2
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)
    ref = cv2.fisheye.undistortPoints(
        pix[front].reshape(-1, 1, 2), K_FISHEYE.K, np.array(list(KB_WIDE.values())), criteria=crit
    ).reshape(-1, 2)
    ref_rays = np.concatenate([ref, np.ones((len(ref), 1))], axis=1)
    ref_rays /= np.linalg.norm(ref_rays, axis=1, keepdims=True)
    np.testing.assert_allclose(rays[front], ref_rays, atol=1e-9)
    R = cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))[0]
    np.testing.assert_allclose(
        undistort_points_to_rays(pix, K_FISHEYE, model, R=R), rays @ R.T, atol=1e-15
    )


def test_piecewise_theta_point_round_trip_is_exact_over_the_valid_field() -> None:
    # Many points take the vectorised seeded path; the reference pixels are
    # the forward model's images of exactly known rays up to 89 degrees.
    model = _angular("piecewise-theta")
    rng = np.random.default_rng(11)
    theta = rng.uniform(0.0, math.radians(89.0), 60_000)
    phi = rng.uniform(-math.pi, math.pi, theta.size)
    xy = np.tan(theta)[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    pix = K_FISHEYE.pixels_from_normalized(model.distort(xy))
    out = undistort_points(pix, K_FISHEYE, model)
    assert np.isfinite(out).all()
    back = distort_points(out, K_FISHEYE, model)
    assert np.abs(back - pix).max() < 1e-9
