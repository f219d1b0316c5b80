"""The real-cubic solver behind every closed-form inverse (model.md section 3).

On a segment where ``f(r) = c0 + c1 r + c2 r^2`` a distorted radius ``r_d`` gives

    c2 r^3 + c1 r^2 + c0 r - r_d = 0,

whose wanted root is the unique real root in the segment's interval. It is found
analytically:

* ``c2`` negligible against the other terms: the numerically stable quadratic
  formula (and, for ``c1`` negligible too, the line ``r = r_d / c0``);
* otherwise the monic cubic is depressed and solved by Cardano's formula (one
  real root, written without the usual cancellation) or by the trigonometric
  form (three real roots, including the double-root limit); the root nearest
  the interval is taken.

The analytic value is then corrected by one Newton step on the original cubic,
which removes the rounding error of the formula (it is ``O(eps * |largest
root|)`` for Cardano); there is no loop and no convergence test. ``r_d = 0``
gives ``r = 0`` exactly.

The kernels are compiled with numba and vectorised over any number of points.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

# A cubic term smaller than this fraction of the slope is dropped before the
# analytic step: the quadratic root is then within ~1e-7 relative of the cubic's
# and the Newton correction brings it to rounding level.
_NEGLIGIBLE = 1e-7
_TWO_PI_3 = 2.0 * math.pi / 3.0


@nb.njit(cache=True, inline="always")
def _nearest(r: float, best: float, lo: float, hi: float) -> float:
    """Of two candidate roots keep the one nearer the interval [lo, hi]."""
    d_new = lo - r if r < lo else (r - hi if r > hi else 0.0)
    d_old = lo - best if best < lo else (best - hi if best > hi else 0.0)
    if math.isnan(best) or d_new < d_old:
        return r
    return best


@nb.njit(cache=True)
def cubic_root_in(c3: float, c2: float, c1: float, c0: float, lo: float, hi: float) -> float:
    """The real root of ``c3 r^3 + c2 r^2 + c1 r + c0`` in ``[lo, hi]`` (``hi`` may be inf).

    Returns the root nearest the interval when rounding puts it just outside,
    and NaN when the polynomial has no real root at all.
    """
    if c0 == 0.0 and lo <= 0.0:
        return 0.0
    r = math.nan
    # Scale of the linear term at a representative radius, to judge c3 and c2.
    r_ref = hi if hi < 1e300 else max(lo, 1.0) * 2.0
    lin = abs(c1) + abs(c2) * r_ref
    if abs(c3) * r_ref * r_ref <= _NEGLIGIBLE * lin:
        if abs(c2) * r_ref <= _NEGLIGIBLE * abs(c1):
            r = -c0 / c1
        else:
            disc = c1 * c1 - 4.0 * c2 * c0
            if disc < 0.0:
                disc = 0.0
            q = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))
            r = _nearest(q / c2, r, lo, hi)
            if q != 0.0:
                r = _nearest(c0 / q, r, lo, hi)
    else:
        a = c2 / c3
        b = c1 / c3
        c = c0 / c3
        shift = a / 3.0
        p = b - a * shift
        qq = ((2.0 / 27.0) * a * a - b / 3.0) * a + c
        half_q = 0.5 * qq
        third_p = p / 3.0
        disc = half_q * half_q + third_p * third_p * third_p
        if disc > 0.0:
            # One real root; A and B = -p/(3A) avoid the cancellation of the
            # textbook form cbrt(-q/2 + sqrt(D)) + cbrt(-q/2 - sqrt(D)).
            big = abs(half_q) + math.sqrt(disc)
            A = -math.copysign(np.cbrt(big), half_q) if half_q != 0.0 else np.cbrt(big)
            t = A - third_p / A if A != 0.0 else 0.0
            r = t - shift
        elif third_p == 0.0:
            r = -shift  # triple root
        else:
            m = 2.0 * math.sqrt(-third_p)
            # cos(3 theta) = (3q / 2p) sqrt(-3/p), written with q/2 and p/3.
            arg = half_q / (third_p * math.sqrt(-third_p))
            if arg > 1.0:
                arg = 1.0
            elif arg < -1.0:
                arg = -1.0
            theta = math.acos(arg) / 3.0
            for k in range(3):
                r = _nearest(m * math.cos(theta - k * _TWO_PI_3) - shift, r, lo, hi)
    if math.isnan(r):
        return r
    # One Newton correction on the original cubic (no loop).
    value = ((c3 * r + c2) * r + c1) * r + c0
    slope = (3.0 * c3 * r + 2.0 * c2) * r + c1
    if slope != 0.0:
        r -= value / slope
    return r


@nb.njit(cache=True, parallel=True)
def _undistort_radial(
    xd: NDArray[np.float64],
    yd: NDArray[np.float64],
    knots_r: NDArray[np.float64],
    knots_rd: NDArray[np.float64],
    coeffs: NDArray[np.float64],
    r_valid: float,
    rd_valid: float,
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    valid: NDArray[np.bool_],
) -> None:
    n = xd.shape[0]
    n_seg = coeffs.shape[0]
    for i in nb.prange(n):
        rd = math.hypot(xd[i], yd[i])
        if rd == 0.0:
            x[i] = 0.0
            y[i] = 0.0
            valid[i] = True
            continue
        if not rd <= rd_valid:  # also catches NaN input
            x[i] = math.nan
            y[i] = math.nan
            valid[i] = False
            continue
        s = 0
        while s < n_seg - 1 and rd > knots_rd[s]:
            s += 1
        lo = 0.0 if s == 0 else knots_r[s - 1]
        hi = knots_r[s] if s < n_seg - 1 else r_valid
        r = cubic_root_in(coeffs[s, 2], coeffs[s, 1], coeffs[s, 0], -rd, lo, hi)
        scale = r / rd
        x[i] = xd[i] * scale
        y[i] = yd[i] * scale
        valid[i] = not math.isnan(r)


def undistort_radial_quadratic(
    xy_d: NDArray[np.float64],
    knots_r: NDArray[np.float64],
    coeffs: NDArray[np.float64],
    r_valid: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Closed-form inverse of a piecewise-quadratic radial model.

    Args:
        xy_d: distorted normalized points ``(..., 2)``.
        knots_r: the S-1 inner knots (undistorted radii) between the S segments.
        coeffs: ``(S, 3)`` coefficients ``(c0, c1, c2)`` of f on each segment.
        r_valid: the valid radius (may be inf); beyond ``r_valid * f(r_valid)``
            points have no trustworthy pre-image.

    Returns:
        ``(xy, valid)``: undistorted points ``(..., 2)`` (NaN where invalid) and
        the validity mask ``(...)``.
    """
    shape = xy_d.shape[:-1]
    flat = np.ascontiguousarray(xy_d, dtype=np.float64).reshape(-1, 2)
    xd = np.ascontiguousarray(flat[:, 0])
    yd = np.ascontiguousarray(flat[:, 1])
    knots_r = np.ascontiguousarray(knots_r, dtype=np.float64)
    coeffs = np.ascontiguousarray(coeffs, dtype=np.float64)
    knots_rd = knots_r * (coeffs[:-1, 0] + knots_r * (coeffs[:-1, 1] + knots_r * coeffs[:-1, 2]))
    if math.isinf(r_valid):
        rd_valid = math.inf
    else:
        c = coeffs[-1]
        rd_valid = r_valid * (c[0] + r_valid * (c[1] + r_valid * c[2]))
    x = np.empty_like(xd)
    y = np.empty_like(yd)
    valid = np.empty(xd.shape, dtype=np.bool_)
    _undistort_radial(xd, yd, knots_r, knots_rd, coeffs, float(r_valid), float(rd_valid), x, y, valid)
    return np.stack([x, y], axis=-1).reshape(*shape, 2), valid.reshape(shape)
