"""The compiled (numba) kernels that fill remap tables, one pixel at a time.

Every kernel ends in the same store: the source ``(u, v)`` of a table entry,
or :data:`OUTSIDE` where it has none, and whether it lies inside the source
image. Purely radial models get fused kernels: the forward model's
coefficient table evaluated in place for undistort tables (compiled per table
shape, writing fixed16 tables directly, bit-equal to ``cv2.convertMaps``) and
the closed-form inverse of :mod:`calib.models.cubic` for distort tables. Angular
models (wide-angle lenses, h in theta) have their own undistort kernel
(:func:`undistort_angular_kernel`) and, with a closed-form inverse, the same
distort kernel planned in theta; every other model's sources are computed by
:mod:`calib.maps` through the model's numpy ``distort`` / ``undistort`` and
stored by :func:`store_tables`.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable

import numba as nb
import numpy as np
from numpy.typing import NDArray

from calib.maps.region import INSIDE_TOLERANCE_PX
from calib.models.cubic import undistort_point
from calib.models.radial_inverse import segment_polynomial, spline_polynomial
from calib.projections.angular import angle_from_axis

#: Table value for entries with no trustworthy source. It is far enough left
#: of the image that even the 8-tap Lanczos kernel sees only border pixels.
OUTSIDE = -16.0


def float32_limits(width: int, height: int) -> tuple[np.float32, np.float32, np.float32]:
    """``(lo, x_hi, y_hi)``: the validity bounds as float32, rounded inwards.

    An entry is inside when its float32 value ``u`` (what ``cv2.remap`` samples)
    satisfies ``-tol <= u <= width - 1 + tol`` (and likewise ``v``). With the
    bounds rounded inwards to float32 the comparison can be made in float32
    (eight lanes a vector instead of four) with the same result as in double.
    """
    tol = INSIDE_TOLERANCE_PX

    def inward(bound: float, towards: float) -> np.float32:
        b = np.float32(bound)
        if (b < bound) if towards > bound else (b > bound):
            b = np.nextafter(b, np.float32(towards))
        return b

    return inward(-tol, 0.0), inward(width - 1 + tol, 0.0), inward(height - 1 + tol, 0.0)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _inside(
    u: np.float32, v: np.float32, lo: np.float32, x_hi: np.float32, y_hi: np.float32
) -> bool:
    """Whether the stored entry (u, v) samples inside the source image (see float32_limits)."""
    return bool((u >= lo) & (u <= x_hi) & (v >= lo) & (v <= y_hi))


@nb.njit(cache=True, inline="always", error_model="numpy")
def _store(
    i: int,
    j: int,
    u: float,
    v: float,
    ok: bool,
    lo: np.float32,
    x_hi: np.float32,
    y_hi: np.float32,
    map_x: NDArray[np.float32],
    map_y: NDArray[np.float32],
    valid: NDArray[np.bool_],
) -> None:
    """Write one table entry: the source (u, v), or OUTSIDE when not ``ok`` (branch-free)."""
    u32 = np.float32(u) if ok else np.float32(OUTSIDE)
    v32 = np.float32(v) if ok else np.float32(OUTSIDE)
    valid[i, j] = _inside(u32, v32, lo, x_hi, y_hi)
    map_x[i, j] = u32
    map_y[i, j] = v32


_INTER_BITS = 5  # cv2.INTER_BITS: fixed16 tables hold positions in 1/32 px
_INTER_TAB = 1 << _INTER_BITS
# The bit offset of y when an int16 pair (x, y) is read as one int32.
_PAIR_SHIFT_Y = 16 if sys.byteorder == "little" else 0
_PAIR_SHIFT_X = 16 - _PAIR_SHIFT_Y
# Positions times 32 are clamped so that the integer position fits int16.
_FIXED_LO, _FIXED_HI = np.float32(-32768.0 * _INTER_TAB), np.float32(32767.0 * _INTER_TAB)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _fixed_position(t: np.float32) -> np.int32:
    """cv2.convertMaps' rounding of a float32 position to 1/32 px, as an int32.

    ``t`` is the position times 32: the fixed16 kernels compute it directly,
    with every pixel-unit constant times 32, which is exactly 32 times the
    float32 ``u`` of the float32 tables (scaling by a power of two commutes
    with every rounding). Clamped so that the whole pixels fit int16
    (``vmaxps`` / ``vminps``; ``t`` is finite or infinite, never NaN, see
    :data:`R_MAX`), then rounded to the nearest integer, ties to even
    (cvRound's rounding; ``rint`` and the conversion compile to one vector
    instruction). The whole pixels are the result ``>> 5`` (a floor), the
    fraction ``& 31``.
    """
    return np.int32(np.rint(min(max(t, _FIXED_LO), _FIXED_HI)))


#: The largest normalized radius an undistort kernel evaluates f at (a ray
#: 0.00006 degrees from the image plane): rays beyond it are outside even
#: where the lens is valid at every radius (``r_valid`` infinite), so every
#: evaluated f, and every source, is finite or infinite, never NaN. Such
#: sources would lie at least ``fx * 1e6`` pixels from the image.
R_MAX = 1e6


@nb.njit(cache=True, inline="always", error_model="numpy")
def _first_column(x: float, width: int) -> int:
    """The first column ``j >= x``, within ``[0, width]`` (NaN: 0).

    Clamped before rounding, so a huge or infinite ``x`` never reaches the
    integer conversion.
    """
    if not x > -1.0:
        return 0
    if not x < width:
        return width
    return math.ceil(x)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _end_column(x: float, width: int) -> int:
    """One past the last column ``j <= x``, within ``[0, width]`` (NaN: 0)."""
    if not x >= 0.0:
        return 0
    if not x < width:
        return width
    return math.floor(x) + 1


#: Row geometry of the output camera, a compile-time case of the undistort
#: kernel: ``x = M_inv (j, i, 1)`` with ``M_inv[1, 0] = M_inv[2, 0] = 0``
#: (no rotation about the optical axis, no tilt: y and 1/Z are constant along
#: a row), with only ``M_inv[2, 0] = 0`` (1/Z constant along a row), or
#: general (a rectification tilt: one division per pixel).
UPRIGHT, AFFINE, PROJECTIVE = 0, 1, 2


def row_geometry(M_inv: NDArray[np.float64]) -> int:
    """The :data:`UPRIGHT` / :data:`AFFINE` / :data:`PROJECTIVE` case of an inverse camera."""
    if M_inv[2, 0] != 0.0:
        return PROJECTIVE
    return AFFINE if M_inv[1, 0] != 0.0 else UPRIGHT


@functools.cache
def undistort_radial_kernel(
    n_seg: int, n_coeffs: int, fixed: bool, even: bool, geometry: int, mask: bool, spline: bool
) -> Callable[..., None]:
    """The fused undistort-table kernel for one shape of coefficient table.

    ``n_seg``, ``n_coeffs``, ``fixed``, ``even``, ``geometry``, ``mask`` and
    ``spline`` are compile-time constants of the returned kernel, so the
    segment choice and Horner's rule unroll, and the pixel loop vectorises.
    With ``spline`` (f C^1 at its knots, as the piecewise models are) and
    rows along which r^2 is a quadratic in the column (no tilt: upright or
    affine rows), each row is split into runs of one segment: the columns
    with r <= knot k are one run around the vertex of that quadratic, found
    from its roots, nested in the next knot's run, so each run is a plain
    loop over one segment's polynomial (the piecewise lens then costs about
    what the single-segment r1r2 does). A pixel within rounding of a knot may
    fall on either side: f is C^1, so both segments agree there to far below
    float32 rounding. With ``spline`` on tilted rows f is evaluated per pixel
    in truncated powers (:func:`calib.models.radial_inverse.spline_polynomial`, ``jumps`` the
    change of polynomial at each knot); otherwise (a lens not C^1) each
    segment's coefficients are chosen per pixel by a chain of selects over
    the knots, which an in-process A/B found slower, the more so the more
    segments (docs/benchmarks.md, "What the kernels' profile found"). numba
    caches one compiled kernel per shape (a handful: r2r4, r1r2, piecewise
    with K segments). The knots and the coefficients (row-major) come as
    tuples: passed by value, they cannot alias the tables being written, so
    they stay in registers (as arrays they are reloaded for every pixel).

    What the profile showed (docs/benchmarks.md, "What the kernels' profile found"): the kernel is bound by its
    arithmetic (a vectorised double multiply-add per term), so each pixel does
    as few as the output camera allows. Along a row the ray is linear in the
    column ``j``, so ``x``, ``y`` and the pixel-scaled ``fx x + skew y`` and
    ``fy y`` are each one multiply-add from row constants (``geometry``
    :data:`UPRIGHT`: ``y`` and ``fy y`` are row constants; :data:`PROJECTIVE`:
    one division per pixel for ``1 / Z``); the column is converted from int32
    (a vector instruction; from int64 it is not one without AVX-512).
    Multiply-adds are fused (``fastmath={"contract"}``: rounding only, the
    tables stay within float32 rounding of the model). With ``even`` (f a
    polynomial in r^2, as ``r2r4``: the coefficients and knots then come in
    powers of r^2) there is no square root. Everything after the float32
    rounding of the source is float32: the validity test (against bounds
    from :func:`float32_limits`) and, with ``fixed`` (positions computed in
    1/32 px, see :func:`_fixed_position`), the fixed16 split, written directly (``fixed_xy``: the ``(H, W, 2)`` int16 table viewed as
    ``(H, W)`` int32, one store per pixel), bit for bit what cv2.convertMaps
    makes of the float32 tables. Without ``mask`` the validity mask is not
    written (``valid`` is a placeholder).

    The kernel fills rows ``[row0, row1)`` and releases the GIL, for
    :func:`calib.parallel.run_chunked`.
    """
    # Rows split into runs of one segment each (see the docstring).
    split = spline and geometry != PROJECTIVE
    # fixed16 kernels compute positions in 1/32 px.
    scale = float(_INTER_TAB) if fixed else 1.0
    scale32 = np.float32(scale)

    @nb.njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
    def pixels(
        i: int, j0: int, j1: int, seg: int,
        row: tuple[float, ...], cam: tuple[float, float, float, float, float],
        knots: tuple[float, ...], coeffs: tuple[float, ...], jumps: tuple[float, ...],
        r2_valid: float, lo: np.float32, x_hi: np.float32, y_hi: np.float32,
        map_x: NDArray[np.float32], map_y: NDArray[np.float32],
        fixed_xy: NDArray[np.int32], fixed_frac: NDArray[np.uint16], valid: NDArray[np.bool_],
    ) -> None:  # fmt: skip
        """Entries ``j0 <= j < j1`` of row ``i``; with ``split`` all on segment ``seg``."""
        X0, Y0, Z0, inv_z0, xa, xb, ya, yb, pa, pb, qa, qb, a00, a10, a20 = row
        fx, skew, fy, u0, v0 = cam
        outside = np.float32(OUTSIDE * scale)
        for jj in range(j0, j1):
            # An unsigned column: numba then does not wrap negative indices
            # (which would make the stores scattered, not vector stores).
            j = np.uint64(jj)
            jf = float(np.int32(jj))
            if geometry == PROJECTIVE:
                inv_z = 1.0 / (Z0 + a20 * jf)
                x = (X0 + a00 * jf) * inv_z
                y = (Y0 + a10 * jf) * inv_z
                px, py = fx * x + skew * y, fy * y
                # 1 / Z > 0 exactly where Z > 0 (in front of the camera).
                ahead = inv_z > 0.0
            elif geometry == AFFINE:
                x, y, px, py = xa + xb * jf, ya + yb * jf, pa + pb * jf, qa + qb * jf
                ahead = inv_z0 > 0.0
            else:
                x, y, px, py = xa + xb * jf, ya, pa + pb * jf, qa
                ahead = inv_z0 > 0.0
            r2 = x * x + y * y
            t = r2 if even else math.sqrt(r2)
            if split:
                # Segment seg's polynomial (the selects on seg are the same for
                # every j: the compiler hoists them out of the loop).
                f = 0.0
                for p in range(n_coeffs - 1, -1, -1):
                    c = coeffs[p]
                    for k in range(n_seg - 1):
                        c = coeffs[(k + 1) * n_coeffs + p] if seg > k else c
                    f = f * t + c if p < n_coeffs - 1 else c
            elif spline:
                f = spline_polynomial(t, knots, coeffs, jumps, n_seg, n_coeffs)
            else:
                f = segment_polynomial(t, t, knots, coeffs, n_seg, n_coeffs)
            ok = ahead & (r2 <= r2_valid)
            u = np.float32(px * f + u0) if ok else outside
            v = np.float32(py * f + v0) if ok else outside
            if mask:
                valid[i, j] = _inside(u, v, lo, x_hi, y_hi)
            if not fixed:
                map_x[i, j] = u
                map_y[i, j] = v
                continue
            tu = _fixed_position(u)
            tv = _fixed_position(v)
            # The int16 pair (x, y) as one int32 store (contiguous, vectorises).
            fixed_xy[i, j] = np.int32(
                (((tu >> _INTER_BITS) & 0xFFFF) << _PAIR_SHIFT_X)
                | (((tv >> _INTER_BITS) & 0xFFFF) << _PAIR_SHIFT_Y)
            )
            fixed_frac[i, j] = np.uint16(
                ((tv & (_INTER_TAB - 1)) << _INTER_BITS) | (tu & (_INTER_TAB - 1))
            )

    @nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy", fastmath={"contract"})
    def kernel(
        row0: int,
        row1: int,
        M_inv: NDArray[np.float64],
        camera: NDArray[np.float64],
        knots: tuple[float, ...],
        coeffs: tuple[float, ...],
        jumps: tuple[float, ...],
        r_valid: float,
        lo: np.float32,
        x_hi: np.float32,
        y_hi: np.float32,
        map_x: NDArray[np.float32],
        map_y: NDArray[np.float32],
        fixed_xy: NDArray[np.int32],
        fixed_frac: NDArray[np.uint16],
        valid: NDArray[np.bool_],
    ) -> None:
        width = fixed_xy.shape[1] if fixed else map_x.shape[1]
        # In pixels, or for fixed16 in 1/32 pixels (see _fixed_position).
        fx, skew, fy = camera[0] * scale, camera[1] * scale, camera[2] * scale
        u0, v0 = camera[3] * scale, camera[4] * scale
        lo, x_hi, y_hi = lo * scale32, x_hi * scale32, y_hi * scale32
        r2_valid = min(r_valid, R_MAX) ** 2
        a00, a10, a20 = M_inv[0, 0], M_inv[1, 0], M_inv[2, 0]
        for i in nb.prange(row0, row1):
            X0 = M_inv[0, 1] * i + M_inv[0, 2]
            Y0 = M_inv[1, 1] * i + M_inv[1, 2]
            Z0 = M_inv[2, 1] * i + M_inv[2, 2]
            inv_z0 = 1.0 / Z0
            # Row constants: x = xa + xb j, y = ya + yb j, and the same scaled to pixels.
            xa, xb, ya, yb = X0 * inv_z0, a00 * inv_z0, Y0 * inv_z0, a10 * inv_z0
            pa, pb, qa, qb = fx * xa + skew * ya, fx * xb + skew * yb, fy * ya, fy * yb
            row = (X0, Y0, Z0, inv_z0, xa, xb, ya, yb, pa, pb, qa, qb, a00, a10, a20)
            cam = (fx, skew, fy, u0, v0)
            if not split:
                pixels(
                    i, 0, width, 0, row, cam, knots, coeffs, jumps, r2_valid,
                    lo, x_hi, y_hi, map_x, map_y, fixed_xy, fixed_frac, valid,
                )  # fmt: skip
                continue
            # r^2 = A j^2 + B j + C along the row; the columns where r <= knot k
            # are one run [a, b) around the vertex, nested in the next knot's.
            # Segment seg covers [a_out, a_in) and [b_in, b_out).
            A = xb * xb + yb * yb
            B = 2.0 * (xa * xb + ya * yb)
            C = xa * xa + ya * ya
            vertex = -B / (2.0 * A) if A > 0.0 else 0.0
            centre = _first_column(vertex, width)
            a_in, b_in = centre, centre
            for seg in range(n_seg):
                if seg == n_seg - 1:
                    a_out, b_out = 0, width
                else:
                    t_k = knots[seg]
                    r2_k = t_k if even else t_k * t_k
                    a_out, b_out = centre, centre
                    disc = B * B - 4.0 * A * (C - r2_k)
                    if A > 0.0 and disc >= 0.0:
                        w = math.sqrt(disc)
                        a_out = _first_column((-B - w) / (2.0 * A), width)
                        b_out = _end_column((-B + w) / (2.0 * A), width)
                    elif A <= 0.0 and r2_k >= C:  # one ray for the whole row
                        a_out, b_out = 0, width
                    a_out, b_out = min(a_out, a_in), max(b_out, b_in)
                for j0, j1 in ((a_out, a_in), (b_in, b_out)):
                    pixels(
                        i, j0, j1, seg, row, cam, knots, coeffs, jumps, r2_valid,
                        lo, x_hi, y_hi, map_x, map_y, fixed_xy, fixed_frac, valid,
                    )  # fmt: skip
                a_in, b_in = a_out, b_out

    return kernel


@functools.cache
def undistort_angular_kernel(
    n_seg: int, n_coeffs: int, even: bool, spline: bool
) -> Callable[..., None]:
    """The fused undistort-table kernel of an angular model (``r_d = theta h(theta)``).

    Per entry, branch-free so the pixel loop vectorises: the ray
    ``M_inv (j, i, 1)``, its angle from the raw camera's axis
    (:func:`calib.projections.angular.angle_from_axis`, no library call), h in
    theta (in theta^2 with ``even``, as Kannala-Brandt's; in truncated powers with
    ``spline``, as piecewise-theta's, see :func:`calib.maps.tables.radial_table`),
    the distorted point ``theta h (X, Y) / |(X, Y)|`` and its pixel. Entries
    whose ray is beyond ``theta_valid`` get :data:`OUTSIDE`. The perspective
    radial kernel (:func:`undistort_radial_kernel`) evaluates f in r and must
    not be given these tables. ``n_seg``, ``n_coeffs``, ``even`` and ``spline``
    are compile-time constants. Writes float32 tables (fixed16 ones are
    converted from them); rows ``[row0, row1)``, for :func:`calib.parallel.run_chunked`.
    """

    @nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy", fastmath={"contract"})
    def kernel(
        row0: int, row1: int, M_inv: NDArray[np.float64], camera: NDArray[np.float64],
        knots: tuple[float, ...], coeffs: tuple[float, ...], jumps: tuple[float, ...],
        theta_valid: float, lo: np.float32, x_hi: np.float32, y_hi: np.float32,
        map_x: NDArray[np.float32], map_y: NDArray[np.float32], valid: NDArray[np.bool_],
    ) -> None:  # fmt: skip
        width = map_x.shape[1]
        fx, skew, fy, u0, v0 = camera[0], camera[1], camera[2], camera[3], camera[4]
        a00, a10, a20 = M_inv[0, 0], M_inv[1, 0], M_inv[2, 0]
        outside = np.float32(OUTSIDE)
        for i in nb.prange(row0, row1):
            X0 = M_inv[0, 1] * i + M_inv[0, 2]
            Y0 = M_inv[1, 1] * i + M_inv[1, 2]
            Z0 = M_inv[2, 1] * i + M_inv[2, 2]
            for jj in range(width):
                j = np.uint64(jj)
                jf = float(np.int32(jj))
                X = X0 + a00 * jf
                Y = Y0 + a10 * jf
                Z = Z0 + a20 * jf
                lateral = math.sqrt(X * X + Y * Y)
                theta = angle_from_axis(lateral, Z)
                t = theta * theta if even else theta
                if spline:
                    h = spline_polynomial(t, knots, coeffs, jumps, n_seg, n_coeffs)
                else:
                    h = segment_polynomial(t, t, knots, coeffs, n_seg, n_coeffs)
                scale = theta * h / lateral if lateral > 0.0 else 0.0
                px = (fx * X + skew * Y) * scale
                py = fy * Y * scale
                ok = theta <= theta_valid
                u = np.float32(px + u0) if ok else outside
                v = np.float32(py + v0) if ok else outside
                valid[i, j] = _inside(u, v, lo, x_hi, y_hi)
                map_x[i, j] = u
                map_y[i, j] = v

    return kernel


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def distort_radial_tables(
    row0: int,
    row1: int,
    A_inv: NDArray[np.float64],
    M: NDArray[np.float64],
    plan: NDArray[np.float64],
    knots_rd: NDArray[np.float64],
    rd_valid: float,
    angular: bool,
    lo: np.float32,
    x_hi: np.float32,
    y_hi: np.float32,
    map_x: NDArray[np.float32],
    map_y: NDArray[np.float32],
    valid: NDArray[np.bool_],
) -> None:
    """Distort tables of a piecewise-quadratic model: the planned closed-form inverse, then ``M``.

    With ``angular`` the plan is in theta (``piecewise-theta``) and the point
    its perspective point (:func:`calib.models.cubic.undistort_point`). Rows
    ``[row0, row1)``, for :func:`calib.parallel.run_chunked`.
    """
    width = valid.shape[1]
    for i in nb.prange(row0, row1):
        for j in range(width):
            xd = A_inv[0, 0] * j + A_inv[0, 1] * i + A_inv[0, 2]
            yd = A_inv[1, 0] * j + A_inv[1, 1] * i + A_inv[1, 2]
            x, y, ok = undistort_point(plan, knots_rd, rd_valid, xd, yd, angular)
            _store_projected(i, j, x, y, ok, M, lo, x_hi, y_hi, map_x, map_y, valid)


@nb.njit(cache=True, inline="always", error_model="numpy")
def _store_projected(
    i: int, j: int, x: float, y: float, ok: bool, M: NDArray[np.float64],
    lo: np.float32, x_hi: np.float32, y_hi: np.float32,
    map_x: NDArray[np.float32], map_y: NDArray[np.float32], valid: NDArray[np.bool_],
) -> None:  # fmt: skip
    """Store the undistorted point ``(x, y)`` seen through the camera ``M`` (in front of it: w > 0)."""
    u = 0.0
    v = 0.0
    if ok:
        w = M[2, 0] * x + M[2, 1] * y + M[2, 2]
        ok = w > 0.0
        u = (M[0, 0] * x + M[0, 1] * y + M[0, 2]) / w
        v = (M[1, 0] * x + M[1, 1] * y + M[1, 2]) / w
    _store(i, j, u, v, ok, lo, x_hi, y_hi, map_x, map_y, valid)


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def store_projected(
    row0: int, row1: int, xy: NDArray[np.float64], ok: NDArray[np.bool_], M: NDArray[np.float64],
    lo: np.float32, x_hi: np.float32, y_hi: np.float32,
    map_x: NDArray[np.float32], map_y: NDArray[np.float32], valid: NDArray[np.bool_],
) -> None:  # fmt: skip
    """Tables from undistorted points ``(H, W, 2)`` and their mask, seen through ``M``; rows ``[row0, row1)``."""
    width = valid.shape[1]
    for i in nb.prange(row0, row1):
        for j in range(width):
            x = xy[i, j, 0]
            y = xy[i, j, 1]
            _store_projected(i, j, x, y, ok[i, j], M, lo, x_hi, y_hi, map_x, map_y, valid)


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def store_tables(
    row0: int,
    row1: int,
    src: NDArray[np.float64],
    ok: NDArray[np.bool_],
    lo: np.float32,
    x_hi: np.float32,
    y_hi: np.float32,
    map_x: NDArray[np.float32],
    map_y: NDArray[np.float32],
    valid: NDArray[np.bool_],
) -> None:
    """Tables from sources ``(H, W, 2)`` computed elsewhere (NaN-safe), rows ``[row0, row1)``."""
    width = valid.shape[1]
    for i in nb.prange(row0, row1):
        for j in range(width):
            u = src[i, j, 0]
            v = src[i, j, 1]
            good = ok[i, j] and math.isfinite(u) and math.isfinite(v)
            _store(i, j, u, v, good, lo, x_hi, y_hi, map_x, map_y, valid)
