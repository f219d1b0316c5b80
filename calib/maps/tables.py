"""Remap look-up tables for ``cv2.remap``, and corrected (or distorted) images.

Two directions, one builder (:func:`build_maps`):

* ``"undistort"``: for every pixel of the corrected output image, where to
  sample the raw image -- the meaning and layout of
  ``cv2.initUndistortRectifyMap``. An output pixel ``q`` is the ray
  ``X = (P R)^-1 q`` (``P`` the new camera matrix, ``R`` the rectification),
  distorted by the lens model and projected with the intrinsics ``A``.
* ``"distort"``: the inverse table, for every pixel of the raw image where to
  sample an ideal undistorted image of camera ``P R``: the raw pixel is
  undistorted (closed form where the model has one, otherwise the generic
  iterative solver with its did-not-converge mask) and projected with ``P R``.

The new camera matrix is either given or follows from ``alpha`` in [0, 1] with
the meaning of ``cv2.getOptimalNewCameraMatrix`` (0: every output pixel valid,
1: every source pixel kept), but it is computed from this model's own valid
region (model.md section 4): the image boundary is undistorted with the exact
inverse and cut at the valid radius, so a lens whose ``r f(r)`` turns over
inside the image never folds the corners back in.

A table entry whose source lies beyond the valid radius (or where the
iterative inverse did not converge, or behind the camera) is set to
:data:`OUTSIDE`, a location ``cv2.remap`` treats as border for every
interpolation; entries whose source is merely outside the image keep their
true coordinates (so ``BORDER_REPLICATE`` and friends behave as with OpenCV's
tables). :attr:`RemapTables.valid` says which entries sample inside the image
(to :data:`INSIDE_TOLERANCE_PX`).

How the tables are computed: purely radial models (``r2r4``, ``r1r2``,
``piecewise``) by the fused kernels of :mod:`calib.maps.kernels` (the forward
model evaluated in place for undistort tables, the closed-form inverse of
:mod:`calib.models.cubic` for distort tables); angular models
(``piecewise-theta``, ``kannala-brandt``) by their own undistort kernel (h in
theta) and, with a closed-form inverse, the same distort kernel planned in
theta; every other case (``opencv5``, iterative inverses) through the model's
own numpy ``distort`` / ``undistort``, then the same store. No table samples a
ray beyond :data:`calib.maps.region.LARGEST_FIELD_DEG` from the raw camera's
axis (a perspective image of 90 degrees is unbounded). The valid region, ROIs and ``alpha``
come from :class:`calib.maps.region.ValidRegion`, traced once per camera and kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeGuard, TypeVar

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray, Intrinsics, checked_size
from calib.errors import InvalidParameterError, ShapeError
from calib.maps.kernels import (
    distort_radial_tables,
    float32_limits,
    row_geometry,
    store_projected,
    store_tables,
    undistort_angular_kernel,
    undistort_radial_kernel,
)
from calib.maps.pool import TABLE_POOL
from calib.maps.region import ValidRegion
from calib.models.angular import AngularModel
from calib.models.base import LensModel, RadialModel
from calib.models.radial_inverse import RadialInverse
from calib.parallel import run_chunked
from calib.points import rotation_matrix
from calib.projections.perspective import homogeneous, project

Direction = Literal["undistort", "distort"]


MapType = Literal["float32", "float32x2", "fixed16"]


DIRECTIONS: tuple[str, ...] = ("undistort", "distort")


MAP_TYPES: tuple[str, ...] = ("float32", "float32x2", "fixed16")


#: Largest map side: fixed16 tables hold integer pixel positions in int16.
MAX_SIDE = 32767


#: The type of :attr:`RemapTables.valid`: the mask, or None where it was not asked for.
Mask = TypeVar("Mask", NDArray[np.bool_], None)


@dataclass(frozen=True)
class RemapTables(Generic[Mask]):
    """Look-up tables for ``cv2.remap(image, map1, map2, interpolation)``.

    Attributes:
        map1: ``"float32"``: x coordinates ``(H, W)`` CV_32FC1;
            ``"float32x2"``: ``(H, W, 2)`` CV_32FC2 (x, y);
            ``"fixed16"``: integer positions ``(H, W, 2)`` CV_16SC2.
        map2: y coordinates ``(H, W)`` CV_32FC1, or for ``"fixed16"`` the
            interpolation-table indices ``(H, W)`` CV_16UC1; None for
            ``"float32x2"``.
        camera_matrix: the new 3x3 camera matrix ``P`` of the undistorted image.
        roi: ``(x, y, w, h)``, a rectangle of the output in which every pixel
            is valid (all of it, ``w`` and ``h`` in pixels; ``(0, 0, 0, 0)``
            when there is none).
        valid: ``(H, W)`` bool, True where the entry samples inside the source
            image and within the model's valid region (its float32 value
            within :data:`INSIDE_TOLERANCE_PX` of the image); None when
            :func:`build_maps` was asked not to compute it (``valid=False``).
    """

    map1: NDArray[Any]
    map2: NDArray[Any] | None
    camera_matrix: FloatArray
    roi: tuple[int, int, int, int]
    valid: Mask


def build_maps(
    intrinsics: Intrinsics,
    model: LensModel,
    size: tuple[int, int],
    *,
    new_camera: ArrayLike | None = None,
    alpha: float | None = None,
    R: ArrayLike | None = None,
    direction: Direction = "undistort",
    map_type: MapType = "float32",
    map1: NDArray[Any] | None = None,
    map2: NDArray[Any] | None = None,
    valid: NDArray[np.bool_] | Literal[False] | None = None,
) -> RemapTables[Any]:
    """Build ``cv2.remap`` tables for a calibrated camera.

    Args:
        intrinsics: the camera matrix ``A`` of the raw image.
        model: its lens model.
        size: ``(width, height)`` of the raw and of the corrected image, as in OpenCV.
        new_camera: the camera matrix ``P`` (3x3, or 3x4 of which the first
            three columns are used) of the undistorted image.
        alpha: instead of ``new_camera``: free scaling in [0, 1] with the
            meaning of ``cv2.getOptimalNewCameraMatrix`` (see
            :func:`optimal_new_camera`). With neither, ``P`` is ``A``.
        R: rectification rotation (3x3 or Rodrigues vector) between the raw
            camera and the undistorted one, as in ``cv2.initUndistortRectifyMap``.
        direction: ``"undistort"`` (output is the corrected image, the source the
            raw one) or ``"distort"`` (output is the raw image, the source an
            ideal undistorted image of camera ``P R`` and the same size).
        map_type: ``"float32"``, ``"float32x2"`` or ``"fixed16"``.
        map1: optional array to write the first table into (as the ``map1``
            argument of ``cv2.initUndistortRectifyMap``), e.g. the previous
            tables of a camera whose maps are rebuilt: the layout of
            :class:`RemapTables` for ``map_type``, C-contiguous and writeable.
            It is returned in the result; without it a new array is allocated.
        map2: likewise for the second table (the ``map2`` argument; None for
            ``"float32x2"``).
        valid: optional ``(H, W)`` bool array for the mask, likewise; or
            False: the mask is not computed (``RemapTables.valid`` is None),
            for callers that need only the tables and the ROI (the ROI comes
            from the camera's valid region, not from the mask), which saves
            computing and writing it.

    Returns:
        The tables, the new camera matrix, the valid-pixel ROI and mask.

    Raises:
        InvalidParameterError: a bad ``size``, ``alpha``, ``direction`` or
            ``map_type``, both ``alpha`` and ``new_camera``, or a singular
            ``new_camera`` / ``R``.
        ShapeError: ``new_camera`` or ``R`` of the wrong shape; ``map1``,
            ``map2`` or ``valid`` of the wrong shape or dtype, not
            C-contiguous, read-only, or overlapping one another.

    Example:
        >>> from calib.models import make_model
        >>> K = Intrinsics(500.0, 0.0, 500.0, 319.5, 239.5)
        >>> lens = make_model("piecewise", {"f1": 0.97, "d1": -0.08, "f2": 0.90}, r2=0.8)
        >>> tables = build_maps(K, lens, (640, 480), alpha=0.0)
        >>> tables.map1.shape, tables.map1.dtype.name, tables.roi
        ((480, 640), 'float32', (0, 0, 640, 480))
        >>> bool(tables.valid.all())
        True
    """
    width, height = checked_size(size, most=MAX_SIDE)
    if direction not in DIRECTIONS:
        raise InvalidParameterError(
            f"direction must be one of {list(DIRECTIONS)}, got {direction!r}"
        )
    if map_type not in MAP_TYPES:
        raise InvalidParameterError(f"map_type must be one of {list(MAP_TYPES)}, got {map_type!r}")
    _check_camera_and_model(intrinsics, model)
    out = _output_tables(map_type, (width, height), map1, map2, valid)
    R_m = _check_rotation(R)
    region = ValidRegion.of(intrinsics, model, (width, height))
    if new_camera is not None and alpha is not None:
        raise InvalidParameterError("give either new_camera or alpha, not both")
    if alpha is not None:
        P = region.optimal_new_camera(_check_alpha(alpha, (width, height)), R_m)
    elif new_camera is not None:
        P = _check_new_camera(new_camera)
    else:
        P = intrinsics.K
    M = P @ R_m
    _fill_tables(intrinsics, model, M, region.r_valid, direction, out)
    roi = region.undistort_roi(M) if direction == "undistort" else region.distort_roi(M)
    return RemapTables(out.map1, out.map2, P, roi, out.valid)


def optimal_new_camera(
    intrinsics: Intrinsics,
    model: LensModel,
    size: tuple[int, int],
    alpha: float,
    R: ArrayLike | None = None,
) -> tuple[FloatArray, tuple[int, int, int, int]]:
    """The new camera matrix for free scaling ``alpha``, and its valid-pixel ROI.

    The meaning of ``cv2.getOptimalNewCameraMatrix`` (``newImgSize = size``,
    principal point not forced to the centre): ``alpha = 0`` maps the largest
    rectangle inside the valid region onto the image (every output pixel
    valid), ``alpha = 1`` its bounding box (every valid source pixel kept),
    and the matrices in between are interpolated linearly. The region is that
    of the exact inverse, cut at the model's valid radius (model.md section 4),
    instead of OpenCV's five fixed-point iterations, which fold the corners of
    a strongly distorting lens back in.

    Args:
        intrinsics: the camera matrix of the raw image.
        model: its lens model.
        size: ``(width, height)``.
        alpha: free scaling in [0, 1].
        R: optional rectification rotation (3x3 or Rodrigues vector).

    Returns:
        ``(P, roi)``: the 3x3 matrix (no skew) and the ROI ``(x, y, w, h)`` of
        the undistorted image in which every pixel is valid.
    """
    width, height = checked_size(size, most=MAX_SIDE)
    _check_camera_and_model(intrinsics, model)
    R_m = _check_rotation(R)
    region = ValidRegion.of(intrinsics, model, (width, height))
    P = region.optimal_new_camera(_check_alpha(alpha, (width, height)), R_m)
    return P, region.undistort_roi(P @ R_m)


def _fused(model: LensModel, direction: str) -> TypeGuard[RadialModel | AngularModel]:
    """Whether a fused kernel builds this table.

    Undistort tables need f(r) alone (a purely radial model) or h(theta) (an
    angular model, :func:`calib.maps.kernels.undistort_angular_kernel`); distort
    tables also its closed-form inverse, which the kernel has for quadratic
    segments (in r, or in theta for ``piecewise-theta``).
    """
    if not (
        isinstance(model, AngularModel) or (isinstance(model, RadialModel) and model.purely_radial)
    ):
        return False
    if direction == "undistort":
        return True
    return model.closed_form_inverse and model.coefficients.shape[1] == 3


@dataclass(frozen=True)
class _Output:
    """The arrays a table is written into (``map1``, ``map2``, ``valid`` as returned)."""

    map_type: str
    shape: tuple[int, int]
    map1: NDArray[Any]
    map2: NDArray[Any] | None
    valid: NDArray[np.bool_] | None

    def float_tables(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """``(map_x, map_y)`` to write float32 sources into (new ones for fixed16)."""
        if self.map_type == "float32x2":
            return self.map1[..., 0], self.map1[..., 1]
        if self.map_type == "fixed16":
            return TABLE_POOL.empty(self.shape, np.float32), TABLE_POOL.empty(
                self.shape, np.float32
            )
        assert self.map2 is not None
        return self.map1, self.map2

    def mask(self) -> NDArray[np.bool_]:
        """The array the kernels write the mask into (a scratch one when none is wanted)."""
        return self.valid if self.valid is not None else TABLE_POOL.empty(self.shape, np.bool_)


#: The dtype and shape (with H, W) of map1 and map2 for each map type.
_LAYOUTS: dict[str, tuple[tuple[Any, bool], tuple[Any, bool] | None]] = {
    "float32": ((np.float32, False), (np.float32, False)),
    "float32x2": ((np.float32, True), None),
    "fixed16": ((np.int16, True), (np.uint16, False)),
}


def _output_tables(
    map_type: str,
    size: tuple[int, int],
    map1: NDArray[Any] | None,
    map2: NDArray[Any] | None,
    valid: NDArray[np.bool_] | Literal[False] | None,
) -> _Output:
    """The caller's arrays, checked against the layout of ``map_type``, or new ones.

    New arrays are separate buffers (not views of one block) from
    :data:`calib.maps.pool.TABLE_POOL`: the memory of dropped tables when some is
    free, as fresh memory's first touch (page faults) costs more than
    computing the tables (docs/benchmarks.md, "What the kernels' profile found"). Callers that keep their arrays
    rebuild into them through ``map1`` / ``map2`` / ``valid`` (OpenCV's
    ``map1`` / ``map2``). ``valid=False``: no mask.
    """
    width, height = size
    layout1, layout2 = _LAYOUTS[map_type]
    if layout2 is None and map2 is not None:
        raise ShapeError(f"map_type {map_type!r} has no map2; got an array for it")
    wanted: list[tuple[str, Any, Any, bool]] = [("map1", map1, *layout1)]
    if valid is not False:
        wanted.append(("valid", valid, np.bool_, False))
    if layout2 is not None:
        wanted.insert(1, ("map2", map2, *layout2))
    given: list[NDArray[Any]] = []
    missing: list[tuple[str, tuple[int, ...], Any]] = []
    arrays: dict[str, NDArray[Any]] = {}
    for name, array, dtype, pair in wanted:
        shape = (height, width, 2) if pair else (height, width)
        if array is None:
            missing.append((name, shape, dtype))
            continue
        want = f"a C-contiguous writeable {np.dtype(dtype).name} array of shape {shape}"
        if not isinstance(array, np.ndarray):
            raise ShapeError(f"{name} must be {want}, got {type(array).__name__}")
        if array.dtype != dtype or array.shape != shape:
            raise ShapeError(
                f"{name} for map_type {map_type!r} must be {want}, "
                f"got {array.dtype.name} of shape {array.shape}"
            )
        if not array.flags.c_contiguous or not array.flags.writeable:
            raise ShapeError(f"{name} must be {want}, got a non-contiguous or read-only array")
        for other in given:
            if np.may_share_memory(array, other):
                raise ShapeError(f"{name} overlaps another output array")
        given.append(array)
        arrays[name] = array
    for name, new_shape, dtype in missing:
        arrays[name] = TABLE_POOL.empty(new_shape, dtype)
    return _Output(
        map_type, (height, width), arrays["map1"], arrays.get("map2"), arrays.get("valid")
    )


#: Pixels per chunk of work shared between threads (calib.parallel):
#: a small share of a table's work, so a late thread delays a call by at most that.
_CHUNK_PIXELS = 1 << 16


def _fill_tables(
    intrinsics: Intrinsics,
    model: LensModel,
    M: FloatArray,
    r_valid: float,
    direction: str,
    out: _Output,
) -> None:
    """Write the tables for the output camera ``M = P R`` into ``out``."""
    height, width = out.shape
    limits = float32_limits(width, height)
    rows = max(1, _CHUNK_PIXELS // width)
    K = intrinsics
    camera = np.array([K.alpha, K.gamma, K.beta, K.u0, K.v0])
    angular = isinstance(model, AngularModel)
    # An angular model's valid field as the largest angle from the axis.
    theta_valid = math.atan(r_valid)
    if direction == "undistort" and isinstance(model, AngularModel):
        f = radial_table(model)
        kernel = undistort_angular_kernel(
            f.coeffs.shape[0], f.coeffs.shape[1], f.even, f.jumps is not None
        )
        jumps = () if f.jumps is None else tuple(f.jumps.ravel().tolist())
        map_x, map_y = out.float_tables()
        coeffs = tuple(f.coeffs.ravel().tolist())
        args = (_inverse(M), camera, f.knots, coeffs, jumps, theta_valid, *limits)
        run_chunked(kernel, height, (*args, map_x, map_y, out.mask()), rows)
        if out.map_type == "fixed16":
            cv2.convertMaps(map_x, map_y, cv2.CV_16SC2, dstmap1=out.map1, dstmap2=out.map2)
        return
    if direction == "undistort" and _fused(model, direction):
        f = radial_table(model)
        fixed = out.map_type == "fixed16"
        M_inv = _inverse(M)
        kernel = undistort_radial_kernel(
            f.coeffs.shape[0],
            f.coeffs.shape[1],
            fixed,
            f.even,
            row_geometry(M_inv),
            out.valid is not None,
            f.jumps is not None,
        )
        jumps = () if f.jumps is None else tuple(f.jumps.ravel().tolist())
        args = (M_inv, camera, f.knots, tuple(f.coeffs.ravel().tolist()), jumps, r_valid, *limits)
        valid = out.valid if out.valid is not None else _NO_MASK
        if fixed:
            fixed_xy = out.map1.view(np.int32).reshape(height, width)
            tables = (_NO_FLOAT, _NO_FLOAT, fixed_xy, out.map2, valid)
        else:
            tables = (*out.float_tables(), _NO_INT32, _NO_UINT16, valid)
        run_chunked(kernel, height, (*args, *tables), rows)
        return
    map_x, map_y = out.float_tables()
    store = (*limits, map_x, map_y, out.mask())
    if _fused(model, direction) and angular:
        # Every raw pixel through the planned inverse's vectorised path, the one
        # points take (RadialInverse: seeded cubic root in theta, tan(theta) /
        # r_d): the per-pixel closed form costs about five times as much in
        # theta (bench_wide). Planned for the table's largest angle.
        inverse = RadialInverse(model.knots, model.coefficients, theta_valid)
        grid = np.empty((height, width, 2))
        grid[..., 0] = np.arange(width, dtype=np.float64)
        grid[..., 1] = np.arange(height, dtype=np.float64)[:, None]
        xy, ok = inverse(grid, pre=_inverse(intrinsics.K)[:2], angular=True)
        run_chunked(store_projected, height, (xy, ok, M, *store), rows)
    elif _fused(model, direction):
        # The model's closed-form inverse, planned for this table's valid
        # radius (the image's corner radius may end it before the fold).
        inverse = RadialInverse(model.knots, model.coefficients, r_valid)
        plan = (inverse.plan, inverse.knots_rd, inverse.rd_valid, False)
        run_chunked(distort_radial_tables, height, (_inverse(intrinsics.K), M, *plan, *store), rows)
    else:
        src, ok = _numpy_sources(intrinsics, model, M, (width, height), r_valid, direction)
        run_chunked(store_tables, height, (src, ok, *store), rows)
    if out.map_type == "fixed16":
        # The distort and generic paths: the same values through cv2.convertMaps.
        cv2.convertMaps(map_x, map_y, cv2.CV_16SC2, dstmap1=out.map1, dstmap2=out.map2)


@dataclass(frozen=True)
class _RadialTable:
    """f as the undistort kernel evaluates it (:func:`radial_table`)."""

    knots: tuple[float, ...]
    coeffs: FloatArray
    even: bool
    jumps: FloatArray | None


#: How far (relative to f's size there) the segments may differ in value and
#: slope at a knot for f to count as C^1 and be evaluated in truncated powers:
#: a few float64 roundings of the coefficients, 1e-13 px at fx = 1000.
_JOIN_TOLERANCE = 1e-15 * 64


def radial_table(model: RadialModel | AngularModel) -> _RadialTable:
    """The radial f as the undistort kernel takes it: knots, coefficients, in r or r^2, selects or jumps.

    For an angular model the same of h in theta (``r`` below reads ``theta``).

    With ``even`` (every odd power's coefficient zero, as ``r2r4``'s) f is a
    polynomial in t = r^2: the coefficients of the even powers and the
    squared knots are used, so the kernel needs no square root. The knot list
    ends in inf (never empty: one segment has no knots). Where the segments
    join with equal value and slope (the piecewise models are C^1 by
    construction) and are at least quadratic, ``jumps`` holds per knot the
    change of polynomial in powers of ``s = t - t_k`` from s^2 up
    (:func:`calib.models.radial_inverse.spline_polynomial`); otherwise it is None and the
    kernel selects each segment's coefficients.
    """
    coeffs = model.coefficients
    knots = model.knots
    even = coeffs.shape[1] > 1 and not coeffs[:, 1::2].any()
    if even:
        knots, coeffs = knots * knots, np.ascontiguousarray(coeffs[:, ::2])
    return _RadialTable(
        (*knots.tolist(), math.inf), coeffs, bool(even), _truncated_powers(knots, coeffs)
    )


def _truncated_powers(knots: FloatArray, coeffs: FloatArray) -> FloatArray | None:
    """``(S - 1, D - 1)``: each knot's change of polynomial in powers s^2..s^D, or None if not C^1."""
    n_seg, n_terms = coeffs.shape
    if n_seg == 1 or n_terms < 3:
        return None
    powers = np.arange(n_terms)
    jumps = np.empty((n_seg - 1, n_terms - 2))
    for k, t_k in enumerate(knots):
        d = coeffs[k + 1] - coeffs[k]
        # Taylor shift to s = t - t_k: e_m = sum_n d_n C(n, m) t_k^(n - m).
        e = np.array(
            [
                sum(math.comb(n, m) * d[n] * t_k ** (n - m) for n in range(m, n_terms))
                for m in range(n_terms)
            ]
        )
        size = 1.0 + float(np.abs(coeffs[k]) @ np.abs(t_k) ** powers)
        if abs(e[0]) > _JOIN_TOLERANCE * size or abs(e[1] * t_k) > _JOIN_TOLERANCE * size:
            return None
        jumps[k] = e[2:]
    return jumps


_NO_FLOAT = np.empty((1, 1), dtype=np.float32)


_NO_INT32 = np.empty((1, 1), dtype=np.int32)


_NO_UINT16 = np.empty((1, 1), dtype=np.uint16)


_NO_MASK = np.empty((1, 1), dtype=np.bool_)


def _inverse(M: FloatArray) -> FloatArray:
    return np.linalg.inv(M).astype(np.float64)


def _numpy_sources(
    intrinsics: Intrinsics,
    model: LensModel,
    M: FloatArray,
    size: tuple[int, int],
    r_valid: float,
    direction: str,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Sources ``(H, W, 2)`` and mask through the model's own distort / undistort."""
    width, height = size
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    grid = np.stack([u, v], axis=-1)
    if direction == "undistort":
        rays = homogeneous(grid) @ np.linalg.inv(M).T
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = rays[..., :2] / rays[..., 2:]
            ok = (rays[..., 2] > 0) & (np.hypot(xy[..., 0], xy[..., 1]) <= r_valid)
        src = intrinsics.pixels_from_normalized(model.distort(np.where(ok[..., None], xy, 0.0)))
        return src, ok
    xy, ok = model.undistort(intrinsics.normalized_from_pixels(grid))
    with np.errstate(invalid="ignore"):
        ok &= np.hypot(xy[..., 0], xy[..., 1]) <= r_valid
    src = project(homogeneous(np.where(ok[..., None], xy, 0.0)), M)
    return src, ok


def _check_camera_and_model(intrinsics: object, model: object) -> None:
    if not isinstance(intrinsics, Intrinsics):
        raise InvalidParameterError(
            f"intrinsics must be calib.Intrinsics, got {type(intrinsics).__name__}"
        )
    if not isinstance(model, LensModel):
        raise InvalidParameterError(f"model must be a calib LensModel, got {type(model).__name__}")


def _check_alpha(alpha: object, size: tuple[int, int]) -> float:
    if min(size) < 2:
        raise InvalidParameterError(
            f"alpha needs an image of at least 2x2 pixels (it maps a rectangle onto the "
            f"pixel centres), got size {size}"
        )
    try:
        a = float(alpha)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"alpha must be a number in [0, 1], got {alpha!r}") from exc
    if not 0.0 <= a <= 1.0:
        raise InvalidParameterError(f"alpha must be in [0, 1], got {alpha!r}")
    return a


def _check_rotation(R: ArrayLike | None) -> FloatArray:
    if R is None:
        return np.eye(3)
    Rm = rotation_matrix(R)
    if not np.isfinite(Rm).all() or abs(np.linalg.det(Rm)) < 1e-12:
        raise InvalidParameterError(f"R must be a finite, invertible 3x3 matrix, got {Rm.tolist()}")
    return Rm


def _check_new_camera(new_camera: ArrayLike) -> FloatArray:
    P = np.asarray(new_camera, dtype=np.float64)
    if P.shape not in ((3, 3), (3, 4)):
        raise ShapeError(f"new_camera must be 3x3 or 3x4, got shape {P.shape}")
    P = P[:, :3].copy()
    if not np.isfinite(P).all() or abs(np.linalg.det(P)) < 1e-12:
        raise InvalidParameterError(
            f"new_camera must be a finite, invertible matrix, got {P.tolist()}"
        )
    return P
