"""GAIC / GMDL (model.md section 6), checked against the formulas by hand."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from calib.calibration.selection import gaic, gmdl, noise_variance, select
from calib.errors import InvalidParameterError


def fit(J: float, N: int, p: int) -> SimpleNamespace:
    return SimpleNamespace(J=J, N=N, p=p)


def test_noise_variance_uses_N_minus_p0() -> None:
    # eps^2 = J(S0) / (d_c N - p0) with d_c = 1, p0 = 2
    assert noise_variance(144.0, 1282) == pytest.approx(144.0 / 1280)


def test_gaic_and_gmdl_by_hand() -> None:
    J, N, p, eps2, L = 100.0, 1000, 3, 0.1, 640.0
    assert gaic(J, N, p, eps2) == pytest.approx(100.0 + 2 * 1003 * 0.1)
    expected = 100.0 - 1003 * 0.1 * math.log(0.1 / 640.0**2)
    assert gmdl(J, N, p, eps2, L) == pytest.approx(expected)


def test_select_names_winners_and_penalises_parameters() -> None:
    N = 1282
    fits = {
        "r2r4": fit(144.88, N, 2),
        "r1r2": fit(145.66, N, 2),
        "piecewise": fit(144.80, N, 3),  # better J but one more parameter
    }
    s = select(fits, L=640.0)
    eps2 = 144.88 / (N - 2)
    assert s.eps2 == pytest.approx(eps2)
    # piecewise gains 0.08 in J but pays 2 eps^2 = 0.226 in GAIC: r2r4 wins
    assert s.gaic["piecewise"] - s.gaic["r2r4"] == pytest.approx(-0.08 + 2 * eps2)
    assert s.gaic_winner == "r2r4"
    assert s.gmdl_winner == "r2r4"
    assert s.winner_among({"r1r2", "piecewise"}) == "piecewise"
    d = s.to_dict()
    assert d["gaic"] == "r2r4" and d["reference"] == "r2r4"
    assert set(d["scores"]) == set(fits)


def test_select_prefers_a_much_better_fit() -> None:
    N = 500
    s = select({"r2r4": fit(100.0, N, 2), "piecewise": fit(60.0, N, 3)}, L=640.0)
    assert s.gaic_winner == "piecewise" and s.gmdl_winner == "piecewise"


def test_select_needs_the_reference() -> None:
    with pytest.raises(InvalidParameterError, match="r2r4"):
        select({"piecewise": fit(1.0, 10, 3)}, L=640.0)


def test_select_rejects_fits_on_different_points() -> None:
    with pytest.raises(InvalidParameterError, match="same points"):
        select({"r2r4": fit(1.0, 10, 2), "r1r2": fit(1.0, 12, 2)}, L=640.0)


def test_gmdl_rejects_zero_noise() -> None:
    with pytest.raises(InvalidParameterError):
        gmdl(0.0, 10, 2, 0.0, 640.0)
