"""The angular (wide-angle) lens models: piecewise-theta and kannala-brandt.

References: OpenCV's cv2.fisheye functions (the Kannala-Brandt forward model and
its inverse), finite differences (the analytic Jacobians), and the guarded
Newton solver of the same model (the closed-form inverse of piecewise-theta).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from calib.errors import InvalidParameterError
from calib.models import MODELS, AngularModel, make_model
from calib.models.keys import parse_model_key
from calib.projections import ANGULAR, PERSPECTIVE

KB = {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 0.00002}
PT = {"f1": 0.97, "d1": -0.06, "f2": 0.9, "f3": 0.83}


def _field(theta_max: float, n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, theta_max, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    return theta, np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def _rays(theta: np.ndarray, d: np.ndarray) -> np.ndarray:
    return np.concatenate([np.sin(theta)[:, None] * d, np.cos(theta)[:, None]], axis=1)


def test_kannala_brandt_matches_opencv_fisheye_forward_and_inverse() -> None:
    kb = make_model("kannala-brandt", KB)
    theta, d = _field(1.45)
    xy = np.tan(theta)[:, None] * d
    D = kb.vector.reshape(4, 1)
    ref = cv2.fisheye.distortPoints(xy.reshape(-1, 1, 2), np.eye(3), D).reshape(-1, 2)
    np.testing.assert_allclose(kb.distort(xy), ref, atol=1e-14, rtol=0)
    back, ok = kb.undistort(ref)
    assert ok.all()
    np.testing.assert_allclose(back, xy, rtol=1e-12, atol=1e-12)
    # OpenCV's own inverse agrees where its default criteria converge (moderate angles)
    inner = theta < 1.0
    cv_back = cv2.fisheye.undistortPoints(ref[inner].reshape(-1, 1, 2), np.eye(3), D).reshape(-1, 2)
    np.testing.assert_allclose(back[inner], cv_back, atol=1e-6)


@pytest.mark.parametrize(("model_id", "params", "options"), [
    ("kannala-brandt", KB, {}),
    ("piecewise-theta", PT, {"theta2": 1.4}),
])  # fmt: skip
def test_jacobians_match_finite_differences(model_id: str, params: dict, options: dict) -> None:
    m = make_model(model_id, params, **options)
    theta, d = _field(1.3, n=60, seed=1)
    xy = np.tan(theta)[:, None] * d
    J, dp = m.jacobian(xy)
    e = 1e-7
    Jn = np.stack(
        [(m.distort(xy + e * u) - m.distort(xy - e * u)) / (2 * e) for u in np.eye(2)], axis=-1
    )
    np.testing.assert_allclose(J, Jn, atol=1e-6)
    v = m.vector
    dpn = np.stack(
        [
            (m.with_params(v + e * u).distort(xy) - m.with_params(v - e * u).distort(xy)) / (2 * e)
            for u in np.eye(len(v))
        ],
        axis=-1,
    )
    assert dp is not None
    np.testing.assert_allclose(dp, dpn, atol=1e-6)


def test_piecewise_theta_is_smooth_and_one_on_the_axis() -> None:
    m = make_model("piecewise-theta", PT, theta2=1.5)
    assert m.projection == ANGULAR and MODELS["piecewise"].projection == PERSPECTIVE
    assert float(m.angle_function(0.0)) == pytest.approx(1.0, abs=1e-15)
    for i, knot in enumerate(m.knots, start=1):
        lo, hi = knot - 1e-9, knot + 1e-9
        assert float(m.angle_function(lo)) == pytest.approx(float(m.angle_function(hi)), abs=1e-8)
        assert float(m.angle_derivative(lo)) == pytest.approx(
            float(m.angle_derivative(hi)), abs=1e-7
        )
        assert float(m.angle_function(knot)) == pytest.approx(PT[f"f{i}"], abs=1e-14)
    assert float(m.angle_function(1.5)) == pytest.approx(PT["f3"], abs=1e-14)
    assert float(m.angle_derivative(0.5)) == pytest.approx(PT["d1"], abs=1e-14)


def test_piecewise_theta_closed_form_equals_the_guarded_newton_solution() -> None:
    m = make_model("piecewise-theta", PT, theta2=1.5)
    rd = np.linspace(0.0, float(m.distorted_radius(2.5)), 5001)
    closed, ok = m.solve_angle(rd)
    newton, ok_n = m._newton_angle(rd)
    assert ok.all() and ok_n.all()
    np.testing.assert_allclose(closed, newton, atol=1e-13)
    np.testing.assert_allclose(m.distorted_radius(closed), rd, atol=1e-14)


@pytest.mark.parametrize("model_id", ["piecewise-theta", "kannala-brandt"])
def test_rays_beyond_ninety_degrees_have_images_but_no_perspective_point(model_id: str) -> None:
    m = make_model(model_id, PT if model_id == "piecewise-theta" else KB,
                   **({"theta2": 1.5} if model_id == "piecewise-theta" else {}))  # fmt: skip
    theta, d = _field(1.75, n=2000, seed=2)  # up to 100 degrees off axis
    rays = _rays(theta, d)
    xy_d, ok = m.distort_rays(rays)
    assert ok.all()
    back, ok_r = m.undistort_rays(xy_d)
    assert ok_r.all()
    np.testing.assert_allclose(back, rays, atol=1e-12)
    xy, ok_p = m.undistort(xy_d)
    beyond = theta >= math.pi / 2
    assert beyond.any()
    assert not ok_p[beyond].any() and np.isnan(xy[beyond]).all()
    np.testing.assert_allclose(xy[~beyond], (np.tan(theta)[:, None] * d)[~beyond], rtol=1e-11)


def test_a_lens_that_folds_masks_the_field_beyond_its_valid_angle() -> None:
    # h falls fast: d(theta h)/d theta = 1 - 3 a theta^2 = 0 at theta = 1 for k1 = -1/3
    m = make_model("kannala-brandt", {"k1": -1.0 / 3.0, "k2": 0.0, "k3": 0.0, "k4": 0.0})
    assert m.valid_angle() == pytest.approx(1.0, abs=1e-9)
    assert isinstance(m, AngularModel)
    theta = np.array([0.5, 0.99, 1.01, 1.4])
    rays = _rays(theta, np.tile([1.0, 0.0], (4, 1)))
    _, ok = m.distort_rays(rays)
    assert ok.tolist() == [True, True, False, False]
    rd_max = float(m.distorted_radius(1.0))
    _, ok = m.undistort(np.array([[0.5 * rd_max, 0.0], [1.01 * rd_max, 0.0]]))
    assert ok.tolist() == [True, False]  # beyond the fold's radius: no pre-image, never folded
    assert m.valid_radius() == pytest.approx(math.tan(1.0), rel=1e-9)


def test_model_keys_name_the_angular_models() -> None:
    assert parse_model_key("piecewise-theta") == parse_model_key("piecewise-theta-3")
    spec = parse_model_key("piecewise-theta-5")
    assert spec.options == {"segments": 5} and spec.key == "piecewise-theta-5"  # type: ignore[union-attr]
    assert parse_model_key("kannala-brandt").key == "kannala-brandt"  # type: ignore[union-attr]
    with pytest.raises(InvalidParameterError, match="no segments"):
        parse_model_key("kannala-brandt-2")
    with pytest.raises(InvalidParameterError, match="theta2"):
        make_model("piecewise-theta", PT)
    with pytest.raises(InvalidParameterError, match="theta2"):
        make_model("piecewise-theta", PT, theta2=4.0)  # beyond 180 degrees
