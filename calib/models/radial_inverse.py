"""The planned closed-form inverse of a radial model for arrays of points.

:class:`RadialInverse` plans a lens's segments once (:func:`calib.models.cubic.plan_segments`)
and inverts arrays of distorted radii with the compiled kernels of :mod:`calib.models.cubic`.
Large arrays take a vectorised path (:func:`seeded_kernel`): a polynomial seed per
segment, planned once from the closed form and checked against it, then the same
Newton steps, branch-free, in chunks on the library's threads.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from typing import Literal

import numba as nb
import numpy as np
from numpy.typing import NDArray

from calib.models.cubic import _undistort_radial, plan_segments
from calib.parallel import run_chunked
from calib.projections.angular import tangent_scale

#: The vectorised path (:func:`seeded_kernel`): r / r_d on each segment as a
#: polynomial in r_d, good to this relative error at least (well inside the
#: Newton steps' basin), then Newton steps.
SEED_TOLERANCE = 1e-3


#: What the vectorised path must reach on the plan's own check (relative to
#: max(1, r)): 1e-14 of a normalized radius is 1e-11 px at fx = 1000.
SEED_CHECK = 1e-14


# Low degrees only: the kernel unrolls the seed (a longer one stays a loop and
# the point loop does not vectorise).
_SEED_DEGREES = (6, 8, 10, 12)


_SEED_NEWTON = 2


#: ``(mids, inv_halves, seeds, cubics, rd_hi, n_terms)``: what :func:`seeded_kernel` takes.
SeedPlan = tuple[
    tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...], float, int
]


_SEED_BLOCK = 512


#: Fractions of the valid radius tried as the end of the seeded range.
_SEED_FOLD_MARGINS = (1.0, 0.95, 0.9, 0.8)


#: The seeded path covers undistorted radii up to this multiple of the last
#: knot (or of 1, for one segment), within the valid radius; points beyond it
#: (far outside any image) take the closed form.
_SEED_REACH = 2.0


@nb.njit(cache=True, inline="always", error_model="numpy")
def segment_polynomial(
    at: float,
    t: float,
    knots: tuple[float, ...],
    coeffs: tuple[float, ...],
    n_seg: int,
    n_terms: int,
) -> float:
    """Horner's rule in ``t`` with the coefficients of the segment of ``at``, branch-free.

    ``coeffs`` row-major ``(n_seg, n_terms)`` as a tuple, lowest power first;
    the segment is chosen by selects over ``knots`` (``at > knots[k]``: beyond
    the last knot the last segment continues). ``n_seg`` and ``n_terms`` are
    compile-time constants of the caller, so the loops unroll and a loop
    around the call vectorises.
    """
    value = 0.0
    for p in range(n_terms - 1, -1, -1):
        c = coeffs[p]
        for k in range(n_seg - 1):
            c = coeffs[(k + 1) * n_terms + p] if at > knots[k] else c
        value = value * t + c if p < n_terms - 1 else c
    return value


@nb.njit(cache=True, inline="always", error_model="numpy")
def spline_polynomial(
    t: float,
    knots: tuple[float, ...],
    base: tuple[float, ...],
    jumps: tuple[float, ...],
    n_seg: int,
    n_terms: int,
) -> float:
    """A piecewise polynomial that is C^1 at its knots, in truncated powers, branch-free.

    ``f(t) = p(t) + sum_k s_k^2 q_k(s_k)`` with ``s_k = max(t - knots[k], 0)``:
    ``base`` starts with the first segment's polynomial ``p`` (``n_terms``
    coefficients, lowest power first; the rest of a coefficient table after
    them is not read) and ``jumps`` row-major per knot the
    ``n_terms - 2`` coefficients of ``q_k`` (lowest power first), the change
    of polynomial at that knot. Equal to :func:`segment_polynomial` of the
    same segments (:func:`calib.maps` makes these tables from them), with a
    max, a subtraction and two multiply-adds per knot instead of a compare
    and a select per coefficient. ``n_seg`` and ``n_terms`` (at least 3) are
    compile-time constants of the caller.
    """
    value = base[n_terms - 1]
    for p in range(n_terms - 2, -1, -1):
        value = value * t + base[p]
    n_jump = n_terms - 2
    for k in range(n_seg - 1):
        s = max(t - knots[k], 0.0)
        q = jumps[k * n_jump + n_jump - 1]
        for p in range(n_jump - 2, -1, -1):
            q = q * s + jumps[k * n_jump + p]
        value += (s * q) * s
    return value


@functools.cache
def seeded_kernel(
    n_seg: int, n_terms: int, use_pre: bool, use_post: bool, angular: bool = False
) -> Callable[..., None]:
    """The vectorised closed-form inverse for ``n_seg`` segments and seeds of ``n_terms`` terms.

    Per point, branch-free (so the loop vectorises, unlike the closed form's
    cube root, arc cosine and cosine, which are library calls on branches):
    the segment by selects over the knots' r_d; a seed ``r = r_d * s(z)``
    with ``s`` the segment's polynomial in ``z = (r_d - mid) / half``
    (:func:`seed_plan`); :data:`_SEED_NEWTON` Newton steps on the segment's
    cubic; the scaling along the ray (``r / r_d``, or with ``angular``, the
    root being the angle theta, ``tan(theta) / r_d`` to the perspective point:
    :func:`calib.projections.angular.tangent_scale`) and the transforms.
    ``src`` and ``out`` are ``(x, y)`` pairs flattened to 1-D. Points beyond
    the seeded range (or NaN, or with ``angular`` at or beyond 90 degrees) get
    ``valid = False`` here and are redone by the closed form (:class:`RadialInverse`).
    """

    @nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
    def kernel(
        start: int,
        stop: int,
        src: NDArray[np.float64],
        pre: NDArray[np.float64],
        post: NDArray[np.float64],
        knots: tuple[float, ...],
        mids: tuple[float, ...],
        inv_halves: tuple[float, ...],
        seeds: tuple[float, ...],
        cubics: tuple[float, ...],
        rd_hi: float,
        out: NDArray[np.float64],
        valid: NDArray[np.bool_],
    ) -> None:
        # Blocks of points, each a plain inner loop over slices with an index
        # known to be >= 0 (no wrap-around select: the one LLVM vectorises).
        for block in nb.prange((stop - start + _SEED_BLOCK - 1) // _SEED_BLOCK):
            first = start + block * _SEED_BLOCK
            n = min(_SEED_BLOCK, stop - first)
            src_b = src[2 * first : 2 * (first + n)]
            out_b = out[2 * first : 2 * (first + n)]
            valid_b = valid[first : first + n]
            for i in range(n):
                xd = src_b[2 * i]
                yd = src_b[2 * i + 1]
                if use_pre:
                    xd, yd = (
                        pre[0, 0] * xd + pre[0, 1] * yd + pre[0, 2],
                        pre[1, 0] * xd + pre[1, 1] * yd + pre[1, 2],
                    )
                rd = math.sqrt(xd * xd + yd * yd)
                mid = mids[0]
                inv_half = inv_halves[0]
                for k in range(n_seg - 1):
                    mid = mids[k + 1] if rd > knots[k] else mid
                    inv_half = inv_halves[k + 1] if rd > knots[k] else inv_half
                z = (rd - mid) * inv_half
                s = segment_polynomial(rd, z, knots, seeds, n_seg, n_terms)
                c0, c1, c2 = cubics[0], cubics[1], cubics[2]
                for k in range(n_seg - 1):
                    c0 = cubics[3 * k + 3] if rd > knots[k] else c0
                    c1 = cubics[3 * k + 4] if rd > knots[k] else c1
                    c2 = cubics[3 * k + 5] if rd > knots[k] else c2
                r = rd * s
                for _ in range(_SEED_NEWTON):
                    value = ((c2 * r + c1) * r + c0) * r - rd
                    slope = (3.0 * c2 * r + 2.0 * c1) * r + c0
                    r -= value / slope
                if angular:
                    scale, front = tangent_scale(r, rd)
                    scale = scale if rd > 0.0 else 0.0
                else:
                    scale, front = (r / rd if rd > 0.0 else 0.0), True
                x = xd * scale
                y = yd * scale
                if use_post:
                    w = post[2, 0] * x + post[2, 1] * y + post[2, 2]
                    x, y = (
                        (post[0, 0] * x + post[0, 1] * y + post[0, 2]) / w,
                        (post[1, 0] * x + post[1, 1] * y + post[1, 2]) / w,
                    )
                out_b[2 * i] = x
                out_b[2 * i + 1] = y
                valid_b[i] = (rd <= rd_hi) & front

    return kernel


def _seed_step(
    r: NDArray[np.float64], rd: NDArray[np.float64], c: NDArray[np.float64]
) -> NDArray[np.float64]:
    for _ in range(_SEED_NEWTON):
        value = ((c[2] * r + c[1]) * r + c[0]) * r - rd
        slope = (3.0 * c[2] * r + 2.0 * c[1]) * r + c[0]
        r = r - value / slope
    return r


def seed_plan(
    inverse: RadialInverse,
    knots_r: NDArray[np.float64],
    coeffs: NDArray[np.float64],
    r_valid: float,
) -> SeedPlan | None:
    """The polynomial seeds of :func:`seeded_kernel` for a planned inverse, or None.

    On each segment ``[rd_lo, rd_hi]`` (the last one ends at the valid radius
    or at :data:`_SEED_REACH` times the last knot, whichever is first; if the
    fit fails there, at a fraction of a finite valid radius, :data:`_SEED_FOLD_MARGINS`)
    ``r / r_d`` is interpolated at Chebyshev points of the exact closed form,
    of the lowest degree in :data:`_SEED_DEGREES` whose seed is within
    :data:`SEED_TOLERANCE` and whose Newton-refined result is within
    :data:`SEED_CHECK` of the closed form on a dense check (4097 points a
    segment). None when no range passes: the closed form is then used
    throughout.

    Returns:
        ``(mids, inv_halves, seeds, cubics, rd_hi, n_terms)`` as the kernel takes them.
    """
    top = _SEED_REACH * max(float(knots_r[-1]) if knots_r.size else 0.0, 1.0)
    # Short of a fold the seeded range stops before it (r(r_d) is singular
    # there); points past it take the closed form.
    for r_top in (min(r_valid * f, top) for f in _SEED_FOLD_MARGINS):
        c = coeffs[-1]
        rd_top = float(r_top * (c[0] + r_top * (c[1] + r_top * c[2])))
        edges = [0.0, *inverse.knots_rd.tolist(), rd_top]
        if not all(b > a for a, b in itertools.pairwise(edges)):
            return None
        for n_terms in (d + 1 for d in _SEED_DEGREES):
            fitted = _fit_seeds(inverse, coeffs, edges, n_terms)
            if fitted is not None:
                mids, inv_halves, seeds = fitted
                cubics = tuple(coeffs[:, :3].ravel().tolist())
                return mids, inv_halves, seeds, cubics, rd_top, n_terms
        if r_top == top:
            return None  # the reach, not a fold, ended the range: a shorter one is no easier
    return None


def _fit_seeds(
    inverse: RadialInverse, coeffs: NDArray[np.float64], edges: list[float], n_terms: int
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]] | None:
    """Seeds of ``n_terms`` terms on the segments between ``edges`` (r_d), or None (see seed_plan)."""
    mids, inv_halves, seeds = [], [], []
    nodes = np.cos(np.pi * (np.arange(n_terms) + 0.5) / n_terms)
    for k in range(coeffs.shape[0]):
        lo, hi = edges[k], edges[k + 1]
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        rd = mid + half * nodes
        cheb = np.polynomial.chebyshev.chebfit(nodes, inverse.exact(rd) / rd, n_terms - 1)
        power = np.polynomial.chebyshev.cheb2poly(cheb)
        power = np.pad(power, (0, n_terms - power.size))  # trailing zeros may be dropped
        check_rd = np.linspace(lo, hi, 4097)[1:]
        exact = inverse.exact(check_rd)
        seed = check_rd * np.polynomial.polynomial.polyval((check_rd - mid) / half, power)
        refined = _seed_step(seed, check_rd, coeffs[k])
        scale = np.maximum(1.0, np.abs(exact))
        if not (
            np.all(np.abs(seed - exact) <= SEED_TOLERANCE * scale)
            and np.all(np.abs(refined - exact) <= SEED_CHECK * scale)
        ):
            return None
        mids.append(mid)
        inv_halves.append(1.0 / half)
        seeds.extend(power.tolist())
    return tuple(mids), tuple(inv_halves), tuple(seeds)


#: Below this many points the compiled kernels run serially: starting threads
#: costs more than it saves on small arrays (a calibration evaluates about a
#: thousand points many times, and under load the thread start dominated).
PARALLEL_MIN_POINTS = 50_000


#: Points per chunk of work shared between threads (a small share of a large call).
CHUNK_POINTS = 1 << 15


#: Below this many points the closed form is used directly: the seeded path
#: gains per point but is planned once per inverse (a fixed cost), and a
#: calibration makes a new lens, with about a thousand points, at every step.
SEEDED_MIN_POINTS = 20_000


class RadialInverse:
    """The closed-form inverse of one piecewise-quadratic radial model, planned once.

    Args:
        knots_r: the S-1 inner knots (undistorted radii) between the S segments.
        coeffs: ``(S, 3)`` coefficients ``(c0, c1, c2)`` of f on each segment.
        r_valid: the valid radius (may be inf); beyond ``r_valid * f(r_valid)``
            points have no trustworthy pre-image.
    """

    def __init__(
        self, knots_r: NDArray[np.float64], coeffs: NDArray[np.float64], r_valid: float
    ) -> None:
        knots_r = np.asarray(knots_r, dtype=np.float64)
        coeffs = np.asarray(coeffs, dtype=np.float64)
        # Segments past the valid radius are never used: r_valid's own segment
        # ends the table there (a knot beyond the fold may have a smaller r_d
        # than r_valid and would otherwise catch points).
        last = int(np.searchsorted(knots_r, r_valid, side="left"))
        knots_r = np.ascontiguousarray(knots_r[:last])
        coeffs = np.ascontiguousarray(coeffs[: last + 1])
        c = coeffs[:-1]
        self.knots_rd = np.ascontiguousarray(
            knots_r * (c[:, 0] + knots_r * (c[:, 1] + knots_r * c[:, 2]))
        )
        if math.isinf(r_valid):
            self.rd_valid = math.inf
        else:
            c = coeffs[-1]
            self.rd_valid = float(r_valid * (c[0] + r_valid * (c[1] + r_valid * c[2])))
        self.plan = plan_segments(knots_r, coeffs, r_valid)
        self._seed_args = (knots_r, coeffs, r_valid)
        # Planned on first use (False: not yet; None: no seeded range).
        self._seeds: SeedPlan | Literal[False] | None = False

    @property
    def seeds(self) -> SeedPlan | None:
        """The vectorised path's seeds (:func:`seed_plan`), planned on first use; None if none."""
        if self._seeds is False:
            self._seeds = seed_plan(self, *self._seed_args)
        return self._seeds

    def exact(self, rd: NDArray[np.float64]) -> NDArray[np.float64]:
        """The closed-form undistorted radius of distorted radii ``rd`` (1-D), NaN where none."""
        points = np.stack([rd, np.zeros_like(rd)], axis=-1)
        xy, _ = self.closed_form(points, _NO_PRE, False, _NO_POST, False, False)
        return xy[:, 0]

    def closed_form(
        self,
        src: NDArray[np.float64],
        pre: NDArray[np.float64],
        use_pre: bool,
        post: NDArray[np.float64],
        use_post: bool,
        angular: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        out = np.empty_like(src)
        valid = np.empty(src.shape[0], dtype=np.bool_)
        args = (
            src,
            pre,
            use_pre,
            post,
            use_post,
            self.plan,
            self.knots_rd,
            self.rd_valid,
            angular,
            out,
            valid,
        )
        n = src.shape[0]
        run_chunked(_undistort_radial, n, args, CHUNK_POINTS if n >= PARALLEL_MIN_POINTS else n)
        return out, valid

    def __call__(
        self,
        points: NDArray[np.float64],
        *,
        pre: NDArray[np.float64] | None = None,
        post: NDArray[np.float64] | None = None,
        angular: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Undistort ``points`` ``(..., 2)``, fused with optional transforms.

        Args:
            points: distorted normalized points, or (with ``pre``) pixels.
            pre: optional ``(2, 3)`` affine map applied first (pixels -> normalized).
            post: optional ``(3, 3)`` homography applied to the undistorted point
                ``(x, y, 1)`` (rectification and new camera matrix).
            angular: the planned radius is the angle theta of an angular model
                (:mod:`calib.models.angular`): points are scaled to their
                perspective points (``tan(theta) / r_d``) and those at or beyond
                90 degrees are invalid.

        Returns:
            ``(out, valid)``: ``(..., 2)`` points (NaN where invalid) and the mask ``(...)``.
        """
        shape = points.shape[:-1]
        src = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        pre_m = np.ascontiguousarray(pre, dtype=np.float64) if pre is not None else _NO_PRE
        post_m = np.ascontiguousarray(post, dtype=np.float64) if post is not None else _NO_POST
        transforms = (pre_m, pre is not None, post_m, post is not None, angular)
        n = src.shape[0]
        if n < SEEDED_MIN_POINTS or self.seeds is None:
            out, valid = self.closed_form(src, *transforms)
            return out.reshape(*shape, 2), valid.reshape(shape)
        *tables, n_terms = self.seeds
        out = np.empty_like(src)
        valid = np.empty(n, dtype=np.bool_)
        kernel = seeded_kernel(
            self.plan.shape[0], n_terms, pre is not None, post is not None, angular
        )
        # (x, y) pairs as one flat array: consecutive in the index, which
        # vectorises (a row stride known only at run time does not)
        knots = (*self.knots_rd.tolist(), math.inf)  # never empty (one segment: no knots)
        flat = (src.reshape(-1), pre_m, post_m, knots, *tables)
        args = (*flat, out.reshape(-1), valid)
        run_chunked(kernel, n, args, CHUNK_POINTS if n >= PARALLEL_MIN_POINTS else n)
        if not valid.all():
            # beyond the seeded range, or NaN: the closed form decides
            redo = np.flatnonzero(~valid)
            out[redo], valid[redo] = self.closed_form(src[redo], *transforms)
        return out.reshape(*shape, 2), valid.reshape(shape)


_NO_PRE = np.zeros((2, 3))


_NO_POST = np.eye(3)
