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
  largest root is taken from the formula and the other two from the quadratic
  left by dividing it out (backward deflation), so a small root is not lost to
  cancellation against large ones. Of the roots in the interval the smallest
  is the wanted one.

The analytic value is then corrected by two Newton steps on the original
cubic (a fixed count: there is no loop and no convergence test), which remove
the rounding error of the formula (``O(eps * |largest root|)`` for Cardano) or
the dropped cubic term, also near the fold where the slope ``g = d(r f)/dr`` is
small and the root ill-conditioned. ``r_d = 0`` gives ``r = 0`` exactly.

The kernels are compiled with numba. Large arrays take a vectorised path
(:func:`seeded_kernel`): a polynomial seed per segment, planned once from the
closed form and checked against it, then the same Newton steps, branch-free.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from calib.projections.angular import tangent_scale

# A quadratic term smaller than this fraction of the linear one at the root is
# dropped (the line); the Newton steps then bring the root to rounding level.
_NEGLIGIBLE = 1e-7


_TWO_PI_3 = 2.0 * math.pi / 3.0


_EPS = 2.220446049250313e-16


@nb.njit(cache=True, inline="always", error_model="numpy")
def _distance(r: float, lo: float, hi: float) -> float:
    if r < lo:
        return lo - r
    if r > hi:
        return r - hi
    return 0.0


@nb.njit(cache=True, inline="always", error_model="numpy")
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


@nb.njit(cache=True, inline="always", error_model="numpy")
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


@nb.njit(cache=True, inline="always", error_model="numpy")
def _depressed(a: float, b: float) -> tuple[float, float, float]:
    """The monic cubic ``r^3 + a r^2 + b r + c`` depressed by ``r = t - shift``.

    Returns ``(shift, p/3, q - c)``: ``t^3 + p t + q = 0`` with ``q`` less the
    constant term, which is added by the caller (for the closed-form inverse it
    is the only term that depends on ``r_d``).
    """
    shift = a / 3.0
    return shift, (b - a * shift) / 3.0, ((2.0 / 27.0) * a * a - b / 3.0) * a


@nb.njit(cache=True, inline="always", error_model="numpy")
def _trigonometric_constants(third_p: float) -> tuple[float, float]:
    """``(m, arg_scale)`` of the trigonometric form for ``p/3 < 0``: ``2 sqrt(-p/3)``, ``1 / ((p/3) sqrt(-p/3))``."""
    root = math.sqrt(-third_p)
    return 2.0 * root, 1.0 / (third_p * root)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _discriminant(half_q: float, third_p: float) -> float:
    return half_q * half_q + third_p * third_p * third_p


@nb.njit(cache=True, inline="always", error_model="numpy")
def _depressed_root(
    half_q: float, third_p: float, shift: float, m: float, arg_scale: float, rank: float
) -> float:
    """A root ``t - shift`` of the depressed cubic ``t^3 + p t + q`` (the one formula).

    With a positive discriminant the one real root, by Cardano's formula
    written without the cancellation of the textbook form
    ``cbrt(-q/2 + sqrt(D)) + cbrt(-q/2 - sqrt(D))`` (``A`` and ``B = -p/(3A)``);
    otherwise the three real roots ``t_k = m cos(theta - 2 pi k / 3)`` with
    ``cos(3 theta) = (3q / 2p) sqrt(-3/p)`` (written with q/2 and p/3), of which
    the one of ``rank`` k (0 the largest, 1 the middle, 2 the smallest) is
    returned; the triple root at ``p = q = 0``; NaN for a negative (unknown) rank.
    ``m`` and ``arg_scale`` come from :func:`_trigonometric_constants`.
    """
    disc = _discriminant(half_q, third_p)
    if disc > 0.0:
        big = abs(half_q) + math.sqrt(disc)
        A = -math.copysign(np.cbrt(big), half_q) if half_q != 0.0 else np.cbrt(big)
        return (A - third_p / A if A != 0.0 else 0.0) - shift
    if third_p == 0.0:
        return -shift  # triple root
    if rank < 0.0:
        return math.nan
    arg = half_q * arg_scale
    if arg > 1.0:
        arg = 1.0
    elif arg < -1.0:
        arg = -1.0
    return m * math.cos(math.acos(arg) / 3.0 - rank * _TWO_PI_3) - shift


@nb.njit(cache=True, inline="always", error_model="numpy")
def _polish(c3: float, c2: float, c1: float, c0: float, r: float) -> float:
    """Two Newton corrections of a root of ``c3 r^3 + c2 r^2 + c1 r + c0``.

    A fixed count: no loop and no convergence test. The analytic value is
    within about eps * |largest root| (or the dropped cubic term) of the
    root; each step squares that error times f''/(2 g), which is large only
    near the fold (g -> 0).
    """
    for _ in range(2):
        value = ((c3 * r + c2) * r + c1) * r + c0
        slope = (3.0 * c3 * r + 2.0 * c2) * r + c1
        if slope != 0.0:
            r -= value / slope
    return r


@nb.njit(cache=True, error_model="numpy")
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
        shift, third_p, q_base = _depressed(c2 / c3, c1 / c3)
        half_q = 0.5 * (q_base + c0 / c3)
        m, arg_scale = (0.0, 0.0)
        if third_p < 0.0:
            m, arg_scale = _trigonometric_constants(third_p)
        # Of three real roots the formula gives the largest in magnitude: t_0
        # when the shift is negative, else t_2.
        r_one = _depressed_root(half_q, third_p, shift, m, arg_scale, 0.0 if shift <= 0.0 else 2.0)
        # The formula's root (the largest in magnitude) is accurate to eps
        # relative; the other two come from dividing it out of the original
        # cubic from the constant term (backward deflation, stable for the
        # largest root): c3 r^3 + ... + c0 = (r - R)(...) has the quadratic
        # factor (-c3 R) r^2 + (c1 + c0 / R) r + c0, whose coefficients carry
        # no cancellation. So a small root is not lost against large ones, and
        # a pair of close roots that rounding hid behind a positive
        # discriminant is still found.
        r = _nearest(r_one, math.nan, lo, hi)
        if r_one != 0.0:
            r = _nearest(_quadratic_root_in(-c3 * r_one, c1 + c0 / r_one, c0, lo, hi), r, lo, hi)
    if math.isnan(r):
        return r
    return _polish(c3, c2, c1, c0, r)


# Columns of a segment plan (see plan_segments).
_LO, _HI, _C0, _C1, _C2, _MODE, _SHIFT, _THIRD_P, _Q_BASE, _INV_C3, _M, _ARG_SCALE, _RANK = range(
    13
)


_PLAN_COLUMNS = 13


# Modes: the general solver (cubic_root_in), or the fast cubic path whose
# constants do not depend on r_d.
_GENERAL, _FAST = 0.0, 1.0


# The fast path needs a well-scaled monic cubic: |c1/c2|, |c0/c2| below this,
# so the formula's rounding (eps times the largest root) stays below ~1e-11.
_WELL_SCALED = 1e4


def _segment_depressed(c: NDArray[np.float64]) -> tuple[float, float, float]:
    """:func:`_depressed` for the cubic ``c2 r^3 + c1 r^2 + c0 r - r_d`` of segment c = (c0, c1, c2)."""
    return _depressed(c[1] / c[2], c[0] / c[2])


def _rank_of_wanted(c: NDArray[np.float64], lo: float, hi: float) -> float:
    """Which trigonometric root k (0 largest, 1 middle, 2 smallest) is wanted on [lo, hi], or -1.

    Roots only cross the wanted one at a double root, i.e. at the fold, so its
    rank among three real roots is the same for every r_d of the segment;
    sampled r_d values confirm it, and any disagreement means "unknown" (the
    general solver is then used for those points).
    """
    shift, third_p, q_base = _segment_depressed(c)
    if third_p >= 0.0:
        return -1.0  # never three real roots
    m, arg_scale = _trigonometric_constants(third_p)
    top = hi if math.isfinite(hi) else max(2.0 * lo, lo + 1.0)
    ranks = set()
    for r in np.linspace(lo, top, 9)[1:-1]:
        rd = r * (c[0] + r * (c[1] + r * c[2]))
        half_q = 0.5 * (q_base - rd / c[2])
        if _discriminant(half_q, third_p) > 0.0:
            continue
        roots = [_depressed_root(half_q, third_p, shift, m, arg_scale, k) for k in (0.0, 1.0, 2.0)]
        ranks.add(int(np.argmin([abs(x - r) for x in roots])))
    if len(ranks) != 1:
        return -1.0
    return float(ranks.pop())


def plan_segments(
    knots_r: NDArray[np.float64], coeffs: NDArray[np.float64], r_valid: float
) -> NDArray[np.float64]:
    """Per-segment constants of the closed-form inverse, computed once per model.

    Returns an ``(S, 13)`` table: interval, coefficients, the solver mode and,
    for the fast mode, the depressed cubic's constants and the rank of the
    wanted root among three real ones.
    """
    n_seg = coeffs.shape[0]
    plan = np.zeros((n_seg, _PLAN_COLUMNS))
    for s in range(n_seg):
        c = coeffs[s]
        lo = 0.0 if s == 0 else float(knots_r[s - 1])
        hi = float(knots_r[s]) if s < n_seg - 1 else float(r_valid)
        plan[s, [_LO, _HI, _C0, _C1, _C2]] = lo, hi, c[0], c[1], c[2]
        plan[s, _MODE] = _GENERAL
        plan[s, _RANK] = -1.0
        if (
            c[2] == 0.0
            or abs(c[1]) > _WELL_SCALED * abs(c[2])
            or abs(c[0]) > _WELL_SCALED * abs(c[2])
        ):
            continue
        shift, third_p, q_base = _segment_depressed(c)
        plan[s, _MODE] = _FAST
        plan[s, [_SHIFT, _THIRD_P, _Q_BASE, _INV_C3]] = shift, third_p, q_base, 1.0 / c[2]
        if third_p < 0.0:
            plan[s, [_M, _ARG_SCALE]] = _trigonometric_constants(third_p)
            plan[s, _RANK] = _rank_of_wanted(c, lo, hi)
    return plan


@nb.njit(cache=True, inline="always", error_model="numpy")
def segment_root(plan: NDArray[np.float64], s: int, rd: float) -> float:
    """The undistorted radius for r_d on segment s of a plan (numba-callable; see RadialInverse)."""
    c0 = plan[s, _C0]
    c1 = plan[s, _C1]
    c2 = plan[s, _C2]
    if plan[s, _MODE] == _FAST:
        half_q = 0.5 * (plan[s, _Q_BASE] - rd * plan[s, _INV_C3])
        r = _depressed_root(
            half_q,
            plan[s, _THIRD_P],
            plan[s, _SHIFT],
            plan[s, _M],
            plan[s, _ARG_SCALE],
            plan[s, _RANK],
        )
        if not math.isnan(r):
            return _polish(c2, c1, c0, -rd, r)
    return cubic_root_in(c2, c1, c0, -rd, plan[s, _LO], plan[s, _HI])


@nb.njit(cache=True, inline="always", error_model="numpy")
def undistort_radius(
    plan: NDArray[np.float64], knots_rd: NDArray[np.float64], rd_valid: float, rd: float
) -> float:
    """The closed-form inverse of one distorted radius ``rd >= 0`` (NaN beyond ``rd_valid``, or NaN).

    The segment is found by comparing r_d with the knots' r_d (increasing on
    the valid range), the radius by :func:`segment_root`; 0 at 0.
    """
    if rd == 0.0:
        return 0.0
    if not rd <= rd_valid:
        return math.nan
    n_seg = plan.shape[0]
    s = 0
    while s < n_seg - 1 and rd > knots_rd[s]:
        s += 1
    return segment_root(plan, s, rd)


@nb.njit(cache=True, inline="always", error_model="numpy")
def undistort_point(
    plan: NDArray[np.float64],
    knots_rd: NDArray[np.float64],
    rd_valid: float,
    xd: float,
    yd: float,
    angular: bool = False,
) -> tuple[float, float, bool]:
    """The closed-form inverse of one distorted normalized point: ``(x, y, ok)``.

    The radius by :func:`undistort_radius`, then the point is scaled along its
    ray: by ``r / r_d`` for a radial model, for an angular one (``angular``: the
    plan's radius is the angle theta) to its perspective point by
    :func:`calib.projections.angular.tangent_scale` (not ok at or beyond 90
    degrees). ``(0, 0, True)`` at the centre; ``(NaN, NaN, False)`` beyond
    ``rd_valid`` (also for NaN input).
    """
    rd = math.sqrt(xd * xd + yd * yd)
    r = undistort_radius(plan, knots_rd, rd_valid, rd)
    if rd == 0.0:
        return 0.0, 0.0, True
    if angular:
        scale, ok = tangent_scale(r, rd)
    else:
        scale, ok = r / rd, not math.isnan(r)
    if not ok:
        return math.nan, math.nan, False
    return xd * scale, yd * scale, True


@nb.njit(cache=True, inline="always", error_model="numpy")
def _undistort_one(
    i: int,
    src: NDArray[np.float64],
    pre: NDArray[np.float64],
    use_pre: bool,
    post: NDArray[np.float64],
    use_post: bool,
    plan: NDArray[np.float64],
    knots_rd: NDArray[np.float64],
    rd_valid: float,
    angular: bool,
    out: NDArray[np.float64],
    valid: NDArray[np.bool_],
) -> None:
    xd = src[i, 0]
    yd = src[i, 1]
    if use_pre:
        xd, yd = (
            pre[0, 0] * xd + pre[0, 1] * yd + pre[0, 2],
            pre[1, 0] * xd + pre[1, 1] * yd + pre[1, 2],
        )
    x, y, ok = undistort_point(plan, knots_rd, rd_valid, xd, yd, angular)
    if use_post:
        w = post[2, 0] * x + post[2, 1] * y + post[2, 2]
        x, y = (
            (post[0, 0] * x + post[0, 1] * y + post[0, 2]) / w,
            (post[1, 0] * x + post[1, 1] * y + post[1, 2]) / w,
        )
    out[i, 0] = x
    out[i, 1] = y
    valid[i] = ok


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _undistort_radial(
    start: int, stop: int,
    src: NDArray[np.float64], pre: NDArray[np.float64], use_pre: bool,
    post: NDArray[np.float64], use_post: bool, plan: NDArray[np.float64],
    knots_rd: NDArray[np.float64], rd_valid: float, angular: bool,
    out: NDArray[np.float64], valid: NDArray[np.bool_],
) -> None:  # fmt: skip
    """Points ``[start, stop)`` (a chunk for calib.parallel.run_chunked)."""
    for i in nb.prange(start, stop):
        _undistort_one(
            i, src, pre, use_pre, post, use_post, plan, knots_rd, rd_valid, angular, out, valid
        )
