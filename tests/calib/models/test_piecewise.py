"""The piecewise model against seed eq. (8), coded here independently."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib import make_model
from calib.errors import InvalidParameterError
from calib.models.piecewise import Piecewise


def seed_eq8(f1: float, d1: float, f2: float, r2: float) -> tuple[float, ...]:
    """(a0, a1, a2, b0, b1, b2) exactly as written in model.md / seed eq. (8)."""
    r1 = r2 / 2
    a0 = 1.0
    a1 = (2 * f1 - 2 - r1 * d1) / r1
    a2 = (1 + r1 * d1 - f1) / r1**2
    b2 = (f2 - f1 - d1 * (r2 - r1)) / (r2 - r1) ** 2
    b1 = d1 - 2 * b2 * r1
    b0 = f1 - d1 * r1 + b2 * r1**2
    return a0, a1, a2, b0, b1, b2


params_st = st.tuples(
    st.floats(0.6, 1.2), st.floats(-1.0, 1.0), st.floats(0.4, 1.3), st.floats(0.05, 3.0)
)


@given(params_st)
def test_two_segments_equal_seed_eq8(p: tuple[float, float, float, float]) -> None:
    f1, d1, f2, r2 = p
    model = make_model("piecewise", {"f1": f1, "d1": d1, "f2": f2}, r2=r2)
    a0, a1, a2, b0, b1, b2 = seed_eq8(f1, d1, f2, r2)
    np.testing.assert_allclose(
        model.coefficients, [[a0, a1, a2], [b0, b1, b2]], rtol=1e-12, atol=1e-12
    )


@given(params_st)
def test_two_segments_value_and_slope_join_at_r1(p: tuple[float, float, float, float]) -> None:
    f1, d1, f2, r2 = p
    model = make_model("piecewise", {"f1": f1, "d1": d1, "f2": f2}, r2=r2)
    (a0, a1, a2), (b0, b1, b2) = model.coefficients
    r1 = r2 / 2
    assert a0 + a1 * r1 + a2 * r1**2 == pytest.approx(f1, abs=1e-12)
    assert b0 + b1 * r1 + b2 * r1**2 == pytest.approx(f1, abs=1e-12)
    assert a1 + 2 * a2 * r1 == pytest.approx(d1, abs=1e-12)
    assert b1 + 2 * b2 * r1 == pytest.approx(d1, abs=1e-12)
    assert float(model.radial_function(0.0)) == 1.0
    assert float(model.radial_function(r2)) == pytest.approx(f2, abs=1e-12)


@settings(max_examples=50)
@given(st.integers(1, 6), st.floats(0.1, 2.0), st.data())
def test_k_segments_interpolate_knots_with_c1_joints(
    k: int, r2: float, data: st.DataObject
) -> None:
    names = Piecewise.param_names_for(segments=k)
    values = {
        n: data.draw(st.floats(-0.5, 0.5) if n == "d1" else st.floats(0.6, 1.2)) for n in names
    }
    model = make_model("piecewise", values, r2=r2, segments=k)
    h = r2 / k
    assert float(model.radial_function(0.0)) == 1.0
    for i in range(1, k + 1):
        assert float(model.radial_function(i * h)) == pytest.approx(values[f"f{i}"], abs=1e-11)
    if k > 1:
        for i in range(1, k):
            left = model.coefficients[i - 1]
            right = model.coefficients[i]
            r = i * h
            val = [c[0] + c[1] * r + c[2] * r * r for c in (left, right)]
            slope = [c[1] + 2 * c[2] * r for c in (left, right)]
            assert val[0] == pytest.approx(val[1], abs=1e-11)
            assert slope[0] == pytest.approx(slope[1], abs=1e-10)
    # r1 belongs to the first segment (knots close a segment on the left).
    assert float(model.radial_derivative(h)) == pytest.approx(values["d1"], abs=1e-10)


def test_beyond_r2_continues_the_last_segment() -> None:
    model = make_model("piecewise", {"f1": 0.97, "d1": -0.08, "f2": 0.9}, r2=1.0)
    b0, b1, b2 = model.coefficients[-1]
    r = np.array([1.2, 1.5])
    np.testing.assert_allclose(model.radial_function(r), b0 + b1 * r + b2 * r * r, rtol=1e-14)


def test_parameter_names_follow_the_seed_order() -> None:
    assert Piecewise.param_names_for(segments=2) == ("f1", "d1", "f2")
    assert Piecewise.param_names_for(segments=4) == ("f1", "d1", "f2", "f3", "f4")
    assert Piecewise.initial_params(segments=3) == {"f1": 1.0, "d1": 0.0, "f2": 1.0, "f3": 1.0}


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({}, "r2"),
        ({"r2": 0.0}, "r2"),
        ({"r2": -1.0}, "r2"),
        ({"r2": float("nan")}, "r2"),
        ({"r2": "wide"}, "r2"),
        ({"r2": 1.0, "segments": 0}, "segments"),
        ({"r2": 1.0, "segments": 2.5}, "segments"),
        ({"r2": 1.0, "segments": True}, "segments"),
    ],
)
def test_rejects_bad_options(options: dict[str, object], match: str) -> None:
    with pytest.raises(InvalidParameterError, match=match):
        make_model("piecewise", None, **options)
