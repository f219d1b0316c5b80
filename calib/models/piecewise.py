"""The analytical piecewise radial model (seed eqs. 6-8, model.md section 2).

K quadratic segments of f(r) on knots ``r_i = i r2 / K``, joined with equal
value and slope, with ``f(0) = 1``. Parameters, in order: ``f1, d1, f2, ...,
fK`` (the values at the knots and the slope at ``r1``), so that K = 2 is the
seed's ``(f1, d1, f2)``. Options: ``r2`` (the largest undistorted radius of the
calibration's feature points; required) and ``segments`` (K, default 2).
Beyond ``r2`` the last segment is continued.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calib.camera import FloatArray, as_points
from calib.errors import InvalidParameterError
from calib.models.base import RadialModel, TabulatedModel

MAX_SEGMENTS = 16


def piecewise_coefficients(params: FloatArray, r2: float, segments: int) -> FloatArray:
    """``(K, 3)`` coefficients ``(c0, c1, c2)`` of each segment in global r.

    Segment 1 from f(0) = 1, f(r1) = f1, f'(r1) = d1; segment i > 1 from the
    value and slope of segment i-1 at ``r_{i-1}`` and ``f(r_i) = f_i``. For K = 2
    this is seed eq. (8). The map from params to coefficients is affine.
    """
    h = r2 / segments
    f_knots = [params[0], *params[2:]]
    d1 = params[1]
    out = np.empty((segments, 3))
    r1 = h
    f1 = f_knots[0]
    out[0] = (1.0, (2.0 * f1 - 2.0 - r1 * d1) / r1, (1.0 + r1 * d1 - f1) / (r1 * r1))
    value, slope = f1, d1
    for i in range(1, segments):
        r_prev = i * h
        q = (f_knots[i] - value - slope * h) / (h * h)
        out[i] = (value - slope * r_prev + q * r_prev * r_prev, slope - 2.0 * q * r_prev, q)
        value, slope = f_knots[i], slope + 2.0 * q * h
    return out


def piecewise_table(span: float, segments: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(knots, base, jac)`` of K segments on ``[0, span]`` (the table a model provides).

    The coefficients are affine in the parameters ``(f1, d1, f2, ..., fK)``;
    the same table serves the piecewise model in r and the one in theta.
    """
    n_p = segments + 1
    base = piecewise_coefficients(np.zeros(n_p), span, segments)
    jac = np.empty((segments, 3, n_p))
    for p in range(n_p):
        unit = np.zeros(n_p)
        unit[p] = 1.0
        jac[:, :, p] = piecewise_coefficients(unit, span, segments) - base
    knots = np.arange(1, segments, dtype=np.float64) * (span / segments)
    return knots, base, jac


def piecewise_param_names(segments: int) -> tuple[str, ...]:
    """``(f1, d1, f2, ..., fK)``: the values at the knots and the slope at the first."""
    return ("f1", "d1", *(f"f{i}" for i in range(2, segments + 1)))


def check_span_options(
    model_id: str, span_name: str, meaning: str, options: dict[str, Any], most: float = math.inf
) -> dict[str, Any]:
    """Validate a piecewise model's options: the knots' span (required) and ``segments``."""
    if span_name not in options:
        raise InvalidParameterError(f"model {model_id!r} needs the option {span_name} ({meaning})")
    try:
        span = float(options[span_name])
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"option {span_name} must be a number, got {options[span_name]!r}"
        ) from exc
    if not (math.isfinite(span) and 0 < span <= most):
        bound = "" if math.isinf(most) else f" and <= {most:.6g}"
        raise InvalidParameterError(f"option {span_name} must be finite, > 0{bound}, got {span}")
    segments = options.get("segments", 2)
    if (
        isinstance(segments, bool)
        or not isinstance(segments, int | np.integer)
        or not (1 <= int(segments) <= MAX_SEGMENTS)
    ):
        raise InvalidParameterError(
            f"option segments must be an integer in [1, {MAX_SEGMENTS}], got {segments!r}"
        )
    return {span_name: span, "segments": int(segments)}


class PiecewiseTable(TabulatedModel):
    """K quadratic segments on knots ``i span / K``, joined with equal value and slope.

    Shared by the piecewise model in r (``span`` = r2) and the one in theta
    (:mod:`calib.models.piecewise_theta`, ``span`` = theta2): the parameters
    ``f1, d1, f2, ..., fK``, the table, the options and the identity start.
    Subclasses name :attr:`span_option` and :attr:`default_segments`.
    """

    def __init__(self, params: Any = None, **options: Any) -> None:
        super().__init__(params, **options)
        # Direct evaluation is a little more accurate than base + jac @ params.
        self._coeffs = np.ascontiguousarray(self.coefficient_table_exact())

    @classmethod
    def param_names_for(cls, **options: Any) -> tuple[str, ...]:
        return piecewise_param_names(int(options.get("segments", cls.default_segments or 2)))

    @classmethod
    def initial_params(cls, **options: Any) -> dict[str, float]:
        return {name: (0.0 if name == "d1" else 1.0) for name in cls.param_names_for(**options)}

    @property
    def span(self) -> float:
        """The last knot (r2 or theta2)."""
        return float(self._options[str(self.span_option)])

    @property
    def segments(self) -> int:
        return int(self._options["segments"])

    def coefficient_table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return piecewise_table(self.span, self.segments)

    def coefficient_table_exact(self) -> FloatArray:
        """The coefficients computed directly from the parameters (no affine split)."""
        return piecewise_coefficients(self._vector, self.span, self.segments)


class Piecewise(PiecewiseTable, RadialModel):
    """Piecewise quadratic f(r) with a closed-form (cubic) inverse per segment."""

    id = "piecewise"
    closed_form_inverse = True
    option_names = ("r2", "segments")
    span_option = "r2"
    default_segments = 2

    def _check_options(self, options: dict[str, Any]) -> dict[str, Any]:
        return check_span_options(self.id, "r2", "largest undistorted radius", options)

    @property
    def r2(self) -> float:
        return self.span

    def distort_r2_jacobian(self, xy: ArrayLike) -> FloatArray:
        """``d distort / d r2`` with the parameters held (analytic).

        The knots scale with r2 while the knot values ``f_i`` and the slope ``d1``
        (per unit of r) are held, so ``f(r; r2, d1) = F(r / r2; r2 d1)`` with F the
        model on unit knots. Hence ``d f / d r2 = -(r / r2) f'(r) + (d1 / r2) d f / d d1``
        and ``d x_d / d r2 = x d f / d r2``.
        """
        pts = as_points(xy)
        r = np.hypot(pts[..., 0], pts[..., 1])
        _, df, _ = self._evaluate(r)
        df_dd1 = self.radial_param_jacobian(r)[..., 1]
        r2, d1 = self.r2, float(self._vector[1])
        return pts * ((-r / r2) * df + (d1 / r2) * df_dd1)[..., None]
