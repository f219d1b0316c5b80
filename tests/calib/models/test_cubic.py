"""The closed-form inverses (calib.models.cubic) over random valid parameters and the hard cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from calib import make_model
from calib.models import radial_inverse
from calib.models.base import RadialModel
from calib.models.cubic import cubic_root_in
from calib.models.piecewise import Piecewise
from calib.models.radial_inverse import RadialInverse

# The inverse r(r_d) is conditioned by 1/g with g = d(r f)/dr: an error of one
# rounding in r_d becomes eps/g in r. Where g < 1e-3 the lens is at its fold and
# no double-precision method reaches 1e-12, so the accuracy claim is made where
# g >= 1e-3; validity there is still checked.
G_MIN = 1e-3
TOL = 1e-12


def check_roundtrip(model: RadialModel, r_max: float, n: int = 2001) -> None:
    r_valid = model.valid_radius(r_max)
    r = np.linspace(0.0, r_valid, n)
    g = model.radial_function(r) + r * model.radial_derivative(r)
    r = r[g >= G_MIN]
    theta = np.linspace(0, 2 * np.pi, r.size)
    xy = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)
    # Both paths of the closed form: point by point, and (where the lens has
    # one) the vectorised seeded path that large arrays take.
    for min_points in (radial_inverse.SEEDED_MIN_POINTS, 1):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(radial_inverse, "SEEDED_MIN_POINTS", min_points)
            back, ok = model.undistort(model.distort(xy))
        assert ok.all()
        err = np.abs(back - xy).max()
        assert err <= TOL, f"round-trip error {err:.3g} for {model!r} ({min_points=})"


@settings(max_examples=300, deadline=None)
@given(
    st.integers(1, 4),
    st.floats(0.05, 2.5),
    st.data(),
)
def test_piecewise_roundtrip_random_valid_parameters(
    k: int, r2: float, data: st.DataObject
) -> None:
    names = Piecewise.param_names_for(segments=k)
    values = {
        n: data.draw(st.floats(-1.5, 1.5) if n == "d1" else st.floats(0.3, 1.6), label=n)
        for n in names
    }
    model = make_model("piecewise", values, r2=r2, segments=k)
    assert isinstance(model, RadialModel)
    # A valid parameter set is one whose r f(r) increases over the points it covers.
    assume(model.valid_radius(r2) >= r2)
    check_roundtrip(model, r_max=2 * r2)


@settings(max_examples=300, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_r1r2_roundtrip_random_valid_parameters(k1: float, k2: float) -> None:
    model = make_model("r1r2", [k1, k2])
    assert isinstance(model, RadialModel)
    assume(model.valid_radius(0.5) >= 0.5)
    check_roundtrip(model, r_max=3.0)


@pytest.mark.parametrize("k2", [0.0, 1e-18, 1e-12, -1e-9, 1e-6, -1e-4])
def test_quadratic_and_linear_limits(k2: float) -> None:
    """c2 -> 0: the cubic degenerates to a quadratic (k1 != 0) and a line (k1 = 0)."""
    for k1 in (0.0, -0.1, 0.07):
        model = make_model("r1r2", [k1, k2])
        assert isinstance(model, RadialModel)
        check_roundtrip(model, r_max=2.0)


def test_double_root_of_the_slope() -> None:
    """k2 = k1^2 / 3 makes g = (1 + k1 r)^2: a double root, g >= 0 everywhere."""
    k1 = -0.3
    model = make_model("r1r2", [k1, k1 * k1 / 3])
    assert isinstance(model, RadialModel)
    assert model.valid_radius() == pytest.approx(1 / 0.3, rel=1e-6)
    check_roundtrip(model, r_max=10.0)


def test_zero_radius_maps_to_centre() -> None:
    model = make_model("piecewise", {"f1": 0.9, "d1": -0.2, "f2": 0.8}, r2=1.0)
    back, ok = model.undistort(np.zeros((3, 2)))
    assert ok.all() and (back == 0.0).all()


def test_points_past_the_last_knot() -> None:
    model = make_model("piecewise", {"f1": 0.97, "d1": -0.06, "f2": 0.9}, r2=0.8)
    assert isinstance(model, RadialModel)
    r = np.linspace(0.8, 0.99 * model.valid_radius(), 500)
    xy = np.stack([r, 0.5 * r], axis=-1) / math.sqrt(1.25)
    back, ok = model.undistort(model.distort(xy))
    assert ok.all() and np.abs(back - xy).max() <= TOL


def test_nan_input_is_invalid() -> None:
    model = make_model("r1r2", [-0.1, 0.01])
    back, ok = model.undistort(np.array([[np.nan, 0.0], [0.1, 0.1]]))
    assert ok.tolist() == [False, True] and np.isnan(back[0]).all()


@given(
    st.floats(-10, 10) | st.sampled_from([0.0, 1e-12, -1e-9]),
    st.floats(-10, 10),
    st.floats(0.1, 10),
    st.floats(0.0, 5.0),
)
def test_cubic_root_in_finds_the_first_root(c3: float, c2: float, c1: float, root: float) -> None:
    """A cubic built around a known root that is its first non-negative one.

    numpy.roots (companion-matrix eigenvalues, an independent method) is used
    only to make sure no other real root lies in [0, root).
    """
    c0 = -(c3 * root**3 + c2 * root**2 + c1 * root)
    slope = 3 * c3 * root**2 + 2 * c2 * root + c1
    assume(slope > 0.05)
    # numpy.roots cannot take tiny leading coefficients; they only add roots near 1/c.
    lead = [c if abs(c) > 1e-12 else 0.0 for c in (c3, c2)]
    coeffs = np.trim_zeros([*lead, c1, c0], "f")
    others = np.roots(coeffs) if len(coeffs) > 1 else np.array([])
    real = others[np.abs(others.imag) <= 1e-9].real
    assume(not np.any((real >= 0) & (real < root - 1e-6)))
    r = cubic_root_in(c3, c2, c1, c0, 0.0, math.inf)
    # One rounding of the terms, divided by the slope: the root's conditioning.
    scale = abs(c3) * root**3 + abs(c2) * root**2 + abs(c1) * root + 1e-300
    assert abs(r - root) <= 4e-16 * scale / slope + 1e-15


def test_valid_radius_before_a_knot_ends_the_inverse_there() -> None:
    """The fold lies in the first segment: r_d values past it must not reach segment 2.

    Reported by the maps work: f1=0.55, d1=-0.9, f2=0.5, r2=1.6 folds at r ~ 0.729,
    before the knot r1 = 0.8, where r f(r) has already fallen again.
    """
    model = make_model("piecewise", {"f1": 0.55, "d1": -0.9, "f2": 0.5}, r2=1.6)
    assert isinstance(model, RadialModel)
    r_valid = model.valid_radius()
    assert r_valid < 0.8
    rd_max = float(model.distort(np.array([[r_valid, 0.0]]))[0, 0])
    xy_d = np.array([[rd_max * 0.999, 0.0], [rd_max * 1.001, 0.0], [0.4459, 0.0], [0.45, 0.0]])
    back, ok = model.undistort(xy_d)
    expected = xy_d[:, 0] <= rd_max
    assert ok.tolist() == expected.tolist()
    assert np.all(np.hypot(back[ok, 0], back[ok, 1]) <= r_valid)
    np.testing.assert_allclose(model.distort(back[ok]), xy_d[ok], atol=1e-12)


@pytest.mark.parametrize(
    ("model_id", "params", "options"),
    [
        ("piecewise", {"f1": 0.87681, "d1": -0.33746, "f2": 0.78199}, {"r2": 1.3878}),
        ("piecewise", {"f1": 0.97, "d1": -0.06, "f2": 0.9}, {"r2": 0.8}),
        (
            "piecewise",
            {"f1": 0.95, "f2": 0.9, "f3": 0.86, "f4": 0.83, "d1": -0.1},
            {"r2": 1.2, "segments": 4},
        ),
        ("r1r2", {"k1": -0.05, "k2": -0.1}, {}),
    ],
)
def test_seeded_path_agrees_with_the_closed_form(
    model_id: str,
    params: dict[str, float],
    options: dict[str, float],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Many points take the vectorised path (polynomial seed + Newton steps)
    # where the lens has one; the reference is the closed form itself, point by
    # point, with the same transforms. Points far beyond the seeded range, at
    # the centre and NaN go through the closed form's own cases.
    model = make_model(model_id, params, **options)
    assert isinstance(model, RadialModel)
    inverse = RadialInverse(model.knots, model.coefficients, model.valid_radius())
    rng = np.random.default_rng(7)
    r = rng.uniform(0.0, 3.0, 5000) ** 2
    theta = rng.uniform(0.0, 2 * np.pi, r.size)
    pts = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)
    pts[:3] = [[0.0, 0.0], [np.nan, 0.1], [1e3, -1e3]]
    pix = pts * 500.0 + [320.0, 240.0]
    pre = np.array([[1 / 500.0, 0.0, -320.0 / 500.0], [0.0, 1 / 500.0, -240.0 / 500.0]])
    post = np.array([[480.0, 0.0, 300.0], [0.0, 480.0, 250.0], [1e-4, 0.0, 1.0]])
    monkeypatch.setattr(radial_inverse, "SEEDED_MIN_POINTS", 1000)
    got, ok = inverse(pix, pre=pre, post=post)
    want, want_ok = inverse.closed_form(pix, pre, True, post, True)
    np.testing.assert_array_equal(ok, want_ok)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[ok], want[ok], rtol=0, atol=1e-9)  # pixels
    assert inverse.seeds is not None  # each of these lenses has a seeded path
