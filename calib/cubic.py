"""The real-cubic solver behind every closed-form inverse (model.md section 3).

On a segment where ``f(r) = c0 + c1 r + c2 r^2`` a distorted radius ``r_d`` gives

    c2 r^3 + c1 r^2 + c0 r - r_d = 0,

whose wanted root is the unique real root in the segment's interval. It is found
analytically:

* ``c2`` small enough that dropping it costs less accuracy than the cubic
  formula's rounding would: the numerically stable quadratic formula (and, for
  ``c1`` negligible too, the line ``r = r_d / c0``);
* otherwise the monic cubic is depressed and solved by Cardano's formula (one
  real root, written without the usual cancellation) or by the trigonometric
  form (three real roots, including the double-root limit), where only the
  largest root is taken from the formula and the other two from deflation by
  Vieta's formulas, so a small root is not lost to cancellation against large
  ones. Of the roots in the interval the smallest is the wanted one.

The analytic value is then corrected by two Newton steps on the original
cubic (a fixed count: there is no loop and no convergence test), which remove
the rounding error of the formula (``O(eps * |largest root|)`` for Cardano) or
the dropped cubic term, also near the fold where the slope ``g = d(r f)/dr`` is
small and the root ill-conditioned. ``r_d = 0`` gives ``r = 0`` exactly.

The kernels are compiled with numba and vectorised over any number of points.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

# A quadratic term smaller than this fraction of the linear one at the root is
# dropped (the line); the Newton steps then bring the root to rounding level.
_NEGLIGIBLE = 1e-7
_TWO_PI_3 = 2.0 * math.pi / 3.0
_EPS = 2.220446049250313e-16


@nb.njit(cache=True, inline="always")
def _distance(r: float, lo: float, hi: float) -> float:
    if r < lo:
        return lo - r
    if r > hi:
        return r - hi
    return 0.0


@nb.njit(cache=True, inline="always")
def _nearest(r: float, best: float, lo: float, hi: float) -> float:
    """Of two candidate roots keep the wanted one.

    Inside the interval the smallest wins: ``r f(r)`` increases from ``lo`` to
    the valid radius, so the first crossing is the root on the valid branch
    (a later one lies past the fold, or is a root of the quadratic
    approximation only). Rounding may put the wanted root just outside, so
    "inside" allows a relative 1e-9, and with no candidate inside the nearest
    one is kept.
    """
    if math.isnan(r):
        return best
    if math.isnan(best):
        return r
    d_new = _distance(r, lo, hi)
    d_old = _distance(best, lo, hi)
    in_new = d_new <= 1e-9 * max(1.0, abs(r))
    in_old = d_old <= 1e-9 * max(1.0, abs(best))
    if in_new and in_old:
        return min(r, best)
    if in_new != in_old:
        return r if in_new else best
    return r if d_new < d_old else best


@nb.njit(cache=True, inline="always")
def _quadratic_root_in(c2: float, c1: float, c0: float, lo: float, hi: float) -> float:
    """The wanted root of ``c2 r^2 + c1 r + c0`` (stable formula; a line when c2 is negligible)."""
    if c1 != 0.0 and abs(c2 * c0) <= _NEGLIGIBLE * c1 * c1:
        r = -c0 / c1  # |c2 r| <= 1e-7 |c1| at the root: the line, refined by Newton later
        return r
    disc = c1 * c1 - 4.0 * c2 * c0
    if disc < 0.0:
        if disc < -1e-12 * c1 * c1:
            return math.nan
        disc = 0.0
    q = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))
    r = math.nan
    if c2 != 0.0:
        r = _nearest(q / c2, r, lo, hi)
    if q != 0.0:
        r = _nearest(c0 / q, r, lo, hi)
    return r


@nb.njit(cache=True)
def cubic_root_in(c3: float, c2: float, c1: float, c0: float, lo: float, hi: float) -> float:
    """The real root of ``c3 r^3 + c2 r^2 + c1 r + c0`` in ``[lo, hi]`` (``hi`` may be inf).

    When several roots lie in the interval the smallest is returned (the one
    on the increasing branch); when rounding puts the root just outside, the
    nearest; NaN when there is no real root.
    """
    if c0 == 0.0 and lo <= 0.0:
        return 0.0
    # The root of the quadratic without c3 tells whether the cubic term matters.
    r = _quadratic_root_in(c2, c1, c0, lo, hi)
    use_quadratic = c3 == 0.0
    if not use_quadratic and not math.isnan(r):
        # Take the path with the smaller expected error before the Newton
        # steps: dropping c3 moves the root by about c3 r^3 / g (g the slope
        # there); the cubic formula is good to about eps |c2 / c3| (the size of
        # the largest root), amplified by r |f'| / g where two roots are close.
        g = abs(2.0 * c2 * r + c1) + 1e-300
        err_quadratic = abs(c3) * r * r * r / g
        err_cubic = _EPS * (abs(c2 / c3) + 1.0) * (1.0 + (abs(c2) + abs(c3) * r) * r / g)
        use_quadratic = err_quadratic <= err_cubic
    if not use_quadratic:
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
            r_one = (A - third_p / A if A != 0.0 else 0.0) - shift
        elif third_p == 0.0:
            r_one = -shift  # triple root
        else:
            # Three real roots (trigonometric form); take the largest in magnitude.
            m = 2.0 * math.sqrt(-third_p)
            # cos(3 theta) = (3q / 2p) sqrt(-3/p), written with q/2 and p/3.
            arg = half_q / (third_p * math.sqrt(-third_p))
            if arg > 1.0:
                arg = 1.0
            elif arg < -1.0:
                arg = -1.0
            theta = math.acos(arg) / 3.0
            r_one = 0.0
            for k in range(3):
                t = m * math.cos(theta - k * _TWO_PI_3) - shift
                if abs(t) > abs(r_one):
                    r_one = t
        # The formula's root is accurate to eps times the largest root; the
        # other two come from deflation by Vieta's formulas (sum -a, product
        # -c), solved by the stable quadratic formula, so a small root is not
        # lost to cancellation against large ones, and a pair of close roots
        # that rounding hid behind a positive discriminant is still found.
        r = _nearest(r_one, math.nan, lo, hi)
        if r_one != 0.0:
            r = _nearest(_quadratic_root_in(1.0, a + r_one, -c / r_one, lo, hi), r, lo, hi)
    if math.isnan(r):
        return r
    # Two Newton corrections on the original cubic: a fixed count, no loop and
    # no convergence test. The analytic value is within about eps * |largest
    # root| (or the dropped cubic term) of the root; each step squares that
    # error times f''/(2 g), which is large only near the fold (g -> 0).
    for _ in range(2):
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
    _undistort_radial(
        xd, yd, knots_r, knots_rd, coeffs, float(r_valid), float(rd_valid), x, y, valid
    )
    return np.stack([x, y], axis=-1).reshape(*shape, 2), valid.reshape(shape)
