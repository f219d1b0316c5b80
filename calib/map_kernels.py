"""The compiled (numba) kernels that fill remap tables, one pixel at a time.

Every kernel ends in the same store: the source ``(u, v)`` of a table entry,
or :data:`OUTSIDE` where it has none, and whether it lies inside the source
image. Purely radial models get fused kernels: the forward model's
coefficient table evaluated in place for undistort tables (compiled per table
shape, writing fixed16 tables directly, bit-equal to ``cv2.convertMaps``) and
the closed-form inverse of :mod:`calib.cubic` for distort tables; every other
model's sources are computed by :mod:`calib.maps` through the model's numpy
``distort`` / ``undistort`` and stored by :func:`store_tables`.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable

import numba as nb
import numpy as np
from numpy.typing import NDArray

from calib.cubic import undistort_point
from calib.region import INSIDE_TOLERANCE_PX

#: Table value for entries with no trustworthy source. It is far enough left
#: of the image that even the 8-tap Lanczos kernel sees only border pixels.
OUTSIDE = -16.0


@nb.njit(cache=True, inline="always", error_model="numpy")
def _store(
    i: int,
    j: int,
    u: float,
    v: float,
    ok: bool,
    x_hi: float,
    y_hi: float,
    map_x: NDArray[np.float32],
    map_y: NDArray[np.float32],
    valid: NDArray[np.bool_],
) -> None:
    """Write one table entry: the source (u, v), or OUTSIDE when not ``ok`` (branch-free)."""
    tol = INSIDE_TOLERANCE_PX
    u = u if ok else OUTSIDE
    v = v if ok else OUTSIDE
    valid[i, j] = (u >= -tol) & (u <= x_hi) & (v >= -tol) & (v <= y_hi)
    map_x[i, j] = u
    map_y[i, j] = v


_INTER_BITS = 5  # cv2.INTER_BITS: fixed16 tables hold positions in 1/32 px
_INTER_TAB = 1 << _INTER_BITS
# Adding and subtracting 1.5 * 2^52 rounds a double to an integer, ties to
# even (without a call to rint, so the loop vectorises).
_ROUND = 6755399441055744.0
# The bit offsets of x and y when an int16 pair (x, y) is read as one int32.
_PAIR_SHIFT_X, _PAIR_SHIFT_Y = (0, 16) if sys.byteorder == "little" else (16, 0)
# Positions times 32 are clamped so that the integer position fits int16.
_FIXED_LO, _FIXED_HI = -32768.0 * _INTER_TAB, 32767.0 * _INTER_TAB


@nb.njit(cache=True, inline="always", error_model="numpy")
def _fixed_position(u: float) -> int:
    """cv2.convertMaps' rounding: the float32 value times 32 to the nearest integer."""
    t = float(np.float32(u)) * _INTER_TAB
    t = _FIXED_LO if t < _FIXED_LO else (_FIXED_HI if t > _FIXED_HI else t)
    return int(np.int32((t + _ROUND) - _ROUND))


@functools.cache
def undistort_radial_kernel(
    n_seg: int, n_coeffs: int, fixed: bool, even: bool, projective: bool
) -> Callable[..., None]:
    """The fused undistort-table kernel for one shape of coefficient table.

    ``n_seg``, ``n_coeffs``, ``fixed``, ``even`` and ``projective`` are
    compile-time constants of the returned kernel, so the segment choice (a chain of selects over the
    knots) and Horner's rule unroll, and the pixel loop vectorises; numba
    caches one compiled kernel per shape (a handful: r2r4, r1r2, piecewise
    with K segments). The knots and the coefficients (row-major) come as
    tuples: passed by value, they cannot alias the tables being written, so
    they stay in registers (as arrays they are reloaded for every pixel,
    four times slower).

    What the profile showed (docs/benchmarks.md): a vectorised pixel costs
    about one double division (``1 / Z``) and one square root, the rest is
    multiply-adds. So the division is made once per row unless
    ``projective`` (the output camera has a projective part along a row,
    ``M_inv[2, 0] != 0``: a rectification tilt; a runtime select would still
    compute the division for every pixel), and with ``even`` (f a polynomial in r^2, as ``r2r4``:
    the coefficients and knots then come in powers of r^2) there is no square
    root either. With ``fixed`` the kernel writes the fixed16 tables directly
    (``fixed_xy``: the ``(H, W, 2)`` int16 table viewed as ``(H, W)`` int32,
    one store per pixel), bit for bit what cv2.convertMaps makes of the
    float32 ones, without those in between.

    The kernel fills rows ``[row0, row1)`` and releases the GIL, for
    :func:`calib.parallel.run_chunked`.
    """

    @nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
    def kernel(
        row0: int,
        row1: int,
        M_inv: NDArray[np.float64],
        camera: NDArray[np.float64],
        knots: tuple[float, ...],
        coeffs: tuple[float, ...],
        r_valid: float,
        x_hi: float,
        y_hi: float,
        map_x: NDArray[np.float32],
        map_y: NDArray[np.float32],
        fixed_xy: NDArray[np.int32],
        fixed_frac: NDArray[np.uint16],
        valid: NDArray[np.bool_],
    ) -> None:
        width = valid.shape[1]
        fx, skew, fy, u0, v0 = camera[0], camera[1], camera[2], camera[3], camera[4]
        r2_valid = r_valid * r_valid
        tol = INSIDE_TOLERANCE_PX
        a00, a10, a20 = M_inv[0, 0], M_inv[1, 0], M_inv[2, 0]
        for i in nb.prange(row0, row1):
            X0 = M_inv[0, 1] * i + M_inv[0, 2]
            Y0 = M_inv[1, 1] * i + M_inv[1, 2]
            Z0 = M_inv[2, 1] * i + M_inv[2, 2]
            inv_z0 = 1.0 / Z0
            for j in range(width):
                inv_z = 1.0 / (Z0 + a20 * j) if projective else inv_z0
                x = (X0 + a00 * j) * inv_z
                y = (Y0 + a10 * j) * inv_z
                r2 = x * x + y * y
                t = r2 if even else math.sqrt(r2)
                # f: the segment's coefficients by selects (beyond the last
                # knot the last segment continues), then Horner in t.
                f = 0.0
                for p in range(n_coeffs - 1, -1, -1):
                    c = coeffs[p]
                    for k in range(n_seg - 1):
                        c = coeffs[(k + 1) * n_coeffs + p] if t > knots[k] else c
                    f = f * t + c
                u = fx * x * f + skew * y * f + u0
                v = fy * y * f + v0
                # 1 / Z > 0 exactly where Z > 0 (in front of the camera).
                ok = (inv_z > 0.0) & (r2 <= r2_valid)
                if not fixed:
                    _store(i, j, u, v, ok, x_hi, y_hi, map_x, map_y, valid)
                    continue
                u = u if ok else OUTSIDE
                v = v if ok else OUTSIDE
                valid[i, j] = (u >= -tol) & (u <= x_hi) & (v >= -tol) & (v <= y_hi)
                iu = _fixed_position(u)
                iv = _fixed_position(v)
                # The int16 pair (x, y) as one int32 store (contiguous, vectorises).
                fixed_xy[i, j] = np.int32(
                    ((iu >> _INTER_BITS) & 0xFFFF) << _PAIR_SHIFT_X
                    | ((iv >> _INTER_BITS) & 0xFFFF) << _PAIR_SHIFT_Y
                )
                fixed_frac[i, j] = (iv & (_INTER_TAB - 1)) * _INTER_TAB + (iu & (_INTER_TAB - 1))

    return kernel  # type: ignore[no-any-return]


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def distort_radial_tables(
    row0: int,
    row1: int,
    A_inv: NDArray[np.float64],
    M: NDArray[np.float64],
    plan: NDArray[np.float64],
    knots_rd: NDArray[np.float64],
    rd_valid: float,
    x_hi: float,
    y_hi: float,
    map_x: NDArray[np.float32],
    map_y: NDArray[np.float32],
    valid: NDArray[np.bool_],
) -> None:
    """Distort tables of a piecewise-quadratic model: the planned closed-form inverse, then ``M``.

    Rows ``[row0, row1)``, for :func:`calib.parallel.run_chunked`.
    """
    width = valid.shape[1]
    for i in nb.prange(row0, row1):
        for j in range(width):
            xd = A_inv[0, 0] * j + A_inv[0, 1] * i + A_inv[0, 2]
            yd = A_inv[1, 0] * j + A_inv[1, 1] * i + A_inv[1, 2]
            x, y, ok = undistort_point(plan, knots_rd, rd_valid, xd, yd)
            u = 0.0
            v = 0.0
            if ok:
                w = M[2, 0] * x + M[2, 1] * y + M[2, 2]
                ok = w > 0.0
                u = (M[0, 0] * x + M[0, 1] * y + M[0, 2]) / w
                v = (M[1, 0] * x + M[1, 1] * y + M[1, 2]) / w
            _store(i, j, u, v, ok, x_hi, y_hi, map_x, map_y, valid)


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def store_tables(
    row0: int,
    row1: int,
    src: NDArray[np.float64],
    ok: NDArray[np.bool_],
    x_hi: float,
    y_hi: float,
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
            _store(i, j, u, v, good, x_hi, y_hi, map_x, map_y, valid)
