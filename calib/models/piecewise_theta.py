"""The piecewise model in the angle from the axis: wide-angle lenses with a closed-form inverse.

``r_d = theta h(theta)`` with h made of K quadratic segments on knots
``theta_i = i theta2 / K``, joined with equal value and slope, ``h(0) = 1``:
the seed's piecewise model (:mod:`calib.models.piecewise`) with the angle
``theta`` in place of the perspective radius ``r = tan(theta)`` (model.md 8).
Parameters ``f1, d1, f2, ..., fK`` (h at the knots, its slope at ``theta_1``);
options ``theta2`` (radians: the largest angle of the calibration's feature
points, set when the fit starts and held during it) and ``segments`` (K, default 3).
``theta h(theta)`` is a cubic per segment, so ``theta`` of a distorted radius
is the closed-form cubic root the radial piecewise inverse uses; the ray is
``(sin theta cos phi, sin theta sin phi, cos theta)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray, as_points
from calib.models.angular import ANGLE_CAP, AngularModel
from calib.models.piecewise import (
    check_span_options,
    piecewise_coefficients,
    piecewise_param_names,
    piecewise_table,
)
from calib.models.radial_inverse import RadialInverse

#: Segments of ``piecewise-theta`` named without ``-K``.
DEFAULT_THETA_SEGMENTS = 3


class PiecewiseTheta(AngularModel):
    """Piecewise quadratic h(theta) with a closed-form (cubic) inverse per segment."""

    id = "piecewise-theta"
    closed_form_inverse = True
    option_names = ("theta2", "segments")
    span_option = "theta2"
    default_segments = DEFAULT_THETA_SEGMENTS

    def __init__(self, params: Any = None, **options: Any) -> None:
        super().__init__(params, **options)
        # Direct evaluation is a little more accurate than base + jac @ params.
        self._coeffs = np.ascontiguousarray(
            piecewise_coefficients(self._vector, self.theta2, self.segments)
        )

    @classmethod
    def param_names_for(cls, **options: Any) -> tuple[str, ...]:
        return piecewise_param_names(int(options.get("segments", DEFAULT_THETA_SEGMENTS)))

    @classmethod
    def initial_params(cls, **options: Any) -> dict[str, float]:
        return {name: (0.0 if name == "d1" else 1.0) for name in cls.param_names_for(**options)}

    def _check_options(self, options: dict[str, Any]) -> dict[str, Any]:
        options = {"segments": DEFAULT_THETA_SEGMENTS, **options}
        return check_span_options(
            self.id, "theta2", "largest angle from the axis, radians", options, most=ANGLE_CAP
        )

    @property
    def theta2(self) -> float:
        return float(self._options["theta2"])

    @property
    def segments(self) -> int:
        return int(self._options["segments"])

    def coefficient_table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return piecewise_table(self.theta2, self.segments)

    def planned_inverse(self) -> RadialInverse:
        """The closed-form inverse of ``theta h(theta)``, planned once (its radius is theta)."""
        if self._inverse is None:
            self._inverse = RadialInverse(self._knots, self._coeffs, self.valid_angle())
        return self._inverse

    def solve_angle(self, rd: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        r = np.asarray(rd, dtype=np.float64)
        points = np.stack([r, np.zeros_like(r)], axis=-1)
        out, ok = self.planned_inverse()(points)
        return out[..., 0], ok

    def undistort(self, xy_d: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        return self.undistort_mapped(xy_d)

    def undistort_mapped(
        self,
        points: ArrayLike,
        pre: FloatArray | None = None,
        post: FloatArray | None = None,
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """One compiled pass: ``pre``, the cubic root in theta, ``tan(theta) / r_d``, ``post``.

        Rays at or beyond 90 degrees (no perspective point) and beyond the valid
        angle are NaN and False in the mask (see :meth:`LensModel.undistort_mapped`).
        """
        pts = as_points(points, "distorted points")
        return self.planned_inverse()(pts, pre=pre, post=post, angular=True)
