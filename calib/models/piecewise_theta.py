"""The piecewise model in the angle from the axis: wide-angle lenses with a closed-form inverse.

``r_d = theta h(theta)`` with h made of K quadratic segments on knots
``theta_i = i theta2 / K``, joined with equal value and slope, ``h(0) = 1``:
the seed's piecewise model (:mod:`calib.models.piecewise`) with the angle
``theta`` in place of the perspective radius ``r = tan(theta)``
(docs/calibration.md, "Wide-angle lenses").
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
from calib.models.base import Masked, Transform
from calib.models.piecewise import PiecewiseTable, check_span_options
from calib.models.radial_inverse import RadialInverse

#: Segments of ``piecewise-theta`` named without ``-K``.
DEFAULT_THETA_SEGMENTS = 3


class PiecewiseTheta(PiecewiseTable, AngularModel):
    """Piecewise quadratic h(theta) with a closed-form (cubic) inverse per segment."""

    id = "piecewise-theta"
    closed_form_inverse = True
    option_names = ("theta2", "segments")
    span_option = "theta2"
    default_segments = DEFAULT_THETA_SEGMENTS

    def _check_options(self, options: dict[str, Any]) -> dict[str, Any]:
        options = {"segments": DEFAULT_THETA_SEGMENTS, **options}
        return check_span_options(
            self.id, "theta2", "largest angle from the axis, radians", options, most=ANGLE_CAP
        )

    @property
    def theta2(self) -> float:
        return self.span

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
        self, points: ArrayLike, pre: Transform = None, post: Transform = None
    ) -> Masked:
        """One compiled pass: ``pre``, the cubic root in theta, ``tan(theta) / r_d``, ``post``.

        Rays at or beyond 90 degrees (no perspective point) and beyond the valid
        angle are NaN and False in the mask (see :meth:`LensModel.undistort_mapped`).
        """
        pts = as_points(points, "distorted points")
        return self.planned_inverse()(pts, pre=pre, post=post, angular=True)
