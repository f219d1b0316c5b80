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
``piecewise``) by fused numba kernels that evaluate the model's coefficient
table in place (undistort; a kernel compiled per table shape, which also
writes fixed16 tables directly, bit-equal to ``cv2.convertMaps``) or its
closed-form inverse per pixel, planned per segment by
:class:`calib.cubic.RadialInverse` (distort); every other case (``opencv5``, iterative inverses) through the
model's own numpy ``distort`` / ``undistort``, then the same store. The valid
region is traced once per camera (intrinsics, model and size) and kept, with
its rectangles per output camera matrix, for the camera's further tables.
"""

from __future__ import annotations

import functools
import math
import threading
import warnings
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, TypeGuard

import cv2
import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray, Intrinsics
from calib.cubic import RadialInverse, segment_root
from calib.errors import InvalidParameterError, ShapeError
from calib.models.base import LensModel, RadialModel
from calib.projection import rotation_matrix

Direction = Literal["undistort", "distort"]
MapType = Literal["float32", "float32x2", "fixed16"]

DIRECTIONS: tuple[str, ...] = ("undistort", "distort")
MAP_TYPES: tuple[str, ...] = ("float32", "float32x2", "fixed16")

#: Table value for entries with no trustworthy source. It is far enough left
#: of the image that even the 8-tap Lanczos kernel sees only border pixels.
OUTSIDE = -16.0
#: A source this close outside the image (pixels) still counts as inside: it is
#: the accuracy the tables are specified to, and cv2.remap blends it with the
#: border at a weight below that.
INSIDE_TOLERANCE_PX = 1e-3
#: Largest map side: fixed16 tables hold integer pixel positions in int16.
MAX_SIDE = 32767
#: Samples per image edge when tracing the valid region's boundary (OpenCV
#: uses 9): about 2 px apart on a 1920 px edge, so a parabola through the
#: extreme sample and its neighbours finds a side's extreme to ~1e-5 px.
_SIDE_SAMPLES = 1025
_ARC_SAMPLES = 720
#: The image's farthest corner radius is widened by this factor before it caps
#: the valid radius: the cap only has to keep far-off table entries finite.
_RADIUS_MARGIN = 1.01


@dataclass(frozen=True)
class RemapTables:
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
            image and within the model's valid region.
    """

    map1: NDArray[Any]
    map2: NDArray[Any] | None
    camera_matrix: FloatArray
    roi: tuple[int, int, int, int]
    valid: NDArray[np.bool_]


# -- entry point ---------------------------------------------------------------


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
) -> RemapTables:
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

    Returns:
        The tables, the new camera matrix, the valid-pixel ROI and mask.

    Raises:
        InvalidParameterError: a bad ``size``, ``alpha``, ``direction`` or
            ``map_type``, both ``alpha`` and ``new_camera``, or a singular
            ``new_camera`` / ``R``.
        ShapeError: ``new_camera`` or ``R`` of the wrong shape.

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
    width, height = _check_size(size, map_type)
    if direction not in DIRECTIONS:
        raise InvalidParameterError(
            f"direction must be one of {list(DIRECTIONS)}, got {direction!r}"
        )
    if map_type not in MAP_TYPES:
        raise InvalidParameterError(f"map_type must be one of {list(MAP_TYPES)}, got {map_type!r}")
    _check_camera_and_model(intrinsics, model)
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
    map1, map2, valid = _fill_tables(
        intrinsics, model, M, (width, height), region.r_valid, direction, map_type
    )
    roi = region.undistort_roi(M) if direction == "undistort" else region.distort_roi(M)
    return RemapTables(map1, map2, P, roi, valid)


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
    width, height = _check_size(size, "float32")
    _check_camera_and_model(intrinsics, model)
    R_m = _check_rotation(R)
    region = ValidRegion.of(intrinsics, model, (width, height))
    P = region.optimal_new_camera(_check_alpha(alpha, (width, height)), R_m)
    return P, region.undistort_roi(P @ R_m)


# -- images --------------------------------------------------------------------

_IMAGE_DEPTHS = (np.uint8, np.uint16, np.float32)


def undistort_image(
    image: NDArray[Any],
    intrinsics: Intrinsics,
    model: LensModel,
    *,
    alpha: float | None = None,
    new_camera: ArrayLike | None = None,
    R: ArrayLike | None = None,
    interpolation: int = cv2.INTER_LINEAR,
    border_mode: int = cv2.BORDER_CONSTANT,
    border_value: float = 0.0,
) -> NDArray[Any]:
    """Correct a raw image through ``cv2.remap`` (``build_maps`` direction ``"undistort"``).

    Args:
        image: ``(H, W)`` or ``(H, W, C)``, any channel count, uint8, uint16 or float32.
        intrinsics: the camera matrix of the raw image.
        model: its lens model.
        alpha: free scaling in [0, 1] (see :func:`optimal_new_camera`).
        new_camera: the new camera matrix instead of ``alpha``; with neither it
            is the raw camera matrix.
        R: optional rectification rotation.
        interpolation: a ``cv2.INTER_*`` flag.
        border_mode: a ``cv2.BORDER_*`` flag.
        border_value: the value of border pixels for ``BORDER_CONSTANT``.

    Returns:
        The corrected image, same shape and dtype. Pixels with no valid source
        are border pixels.

    Raises:
        ShapeError: not an image array of a supported depth.
    """
    return _remap_image(
        image,
        intrinsics,
        model,
        "undistort",
        alpha,
        new_camera,
        R,
        interpolation,
        border_mode,
        border_value,
    )


def distort_image(
    image: NDArray[Any],
    intrinsics: Intrinsics,
    model: LensModel,
    *,
    alpha: float | None = None,
    new_camera: ArrayLike | None = None,
    R: ArrayLike | None = None,
    interpolation: int = cv2.INTER_LINEAR,
    border_mode: int = cv2.BORDER_CONSTANT,
    border_value: float = 0.0,
) -> NDArray[Any]:
    """Render the raw (distorted) view of an ideal image (``build_maps`` direction ``"distort"``).

    Args:
        image: the ideal undistorted image of camera ``new_camera`` (or the one
            ``alpha`` gives, or the raw camera matrix), ``(H, W)`` or ``(H, W, C)``,
            uint8, uint16 or float32. The raw image has the same size.
        intrinsics, model, alpha, new_camera, R, interpolation, border_mode,
            border_value: as for :func:`undistort_image`.

    Returns:
        The distorted image, same shape and dtype.

    Raises:
        ShapeError: not an image array of a supported depth.
    """
    return _remap_image(
        image,
        intrinsics,
        model,
        "distort",
        alpha,
        new_camera,
        R,
        interpolation,
        border_mode,
        border_value,
    )


def _remap_image(
    image: NDArray[Any],
    intrinsics: Intrinsics,
    model: LensModel,
    direction: Direction,
    alpha: float | None,
    new_camera: ArrayLike | None,
    R: ArrayLike | None,
    interpolation: int,
    border_mode: int,
    border_value: float,
) -> NDArray[Any]:
    _check_image(image)
    size = (image.shape[1], image.shape[0])
    tables = build_maps(
        intrinsics, model, size, new_camera=new_camera, alpha=alpha, R=R, direction=direction
    )
    return remap_image(image, tables, interpolation, border_mode, border_value)


def _check_image(image: object) -> None:
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
        shape = getattr(image, "shape", None)
        raise ShapeError(f"image must be a non-empty (H, W) or (H, W, C) array, got shape {shape}")
    if image.dtype not in _IMAGE_DEPTHS:
        raise ShapeError(f"image dtype must be uint8, uint16 or float32, got {image.dtype}")


def remap_image(
    image: NDArray[Any],
    tables: RemapTables,
    interpolation: int = cv2.INTER_LINEAR,
    border_mode: int = cv2.BORDER_CONSTANT,
    border_value: float = 0.0,
) -> NDArray[Any]:
    """``cv2.remap`` of an image through tables already built (e.g. cached ones).

    Any channel count: OpenCV's remap takes at most 4 channels at once with
    some interpolations, so wider images go through in chunks of 4.
    """
    _check_image(image)
    src = np.ascontiguousarray(image)
    if src.ndim == 2 or src.shape[2] <= 4:
        out = cv2.remap(
            src,
            tables.map1,
            tables.map2,
            interpolation,
            borderMode=border_mode,
            borderValue=border_value,
        )
        return out.reshape(image.shape)
    chunks = [
        remap_image(src[:, :, c : c + 4], tables, interpolation, border_mode, border_value)
        for c in range(0, src.shape[2], 4)
    ]
    return np.concatenate(chunks, axis=2)


# -- the valid region and the new camera matrix ---------------------------------


@dataclass(frozen=True)
class ValidRegion:
    """The raw image's pre-image within the valid radius, traced on its boundary.

    Attributes:
        r_valid: the valid radius (normalized units): ``model.valid_radius`` up
            to the undistorted radius of the image's farthest boundary point.
        sides: undistorted rays ``(4, n, 3)`` of the left, right, top and bottom
            image edges at the parameters :data:`EDGE_T` (NaN where beyond the
            valid radius).
        arc: undistorted rays ``(m, 3)`` of the valid-radius circle that lie
            inside the image (empty when the circle is outside it).
        intrinsics, model, size: what it was traced for.
    """

    r_valid: float
    sides: FloatArray
    arc: FloatArray
    intrinsics: Intrinsics
    model: LensModel
    size: tuple[int, int]
    #: Results per output camera (``_rectangles`` and ``distort_roi`` by ``M``).
    _memo: dict[tuple[str, bytes], Any] = field(default_factory=dict, compare=False, repr=False)

    def _memoised(self, name: str, M: FloatArray, compute: Callable[[], Any]) -> Any:
        key = (name, np.ascontiguousarray(M, dtype=np.float64).tobytes())
        result = self._memo.get(key)
        if result is None:
            if len(self._memo) > 64:
                self._memo.clear()
            result = self._memo[key] = compute()
        return result

    @classmethod
    def of(cls, intrinsics: Intrinsics, model: LensModel, size: tuple[int, int]) -> ValidRegion:
        """The region of a camera, traced once and kept for the next tables of that camera.

        Tables for other ``alpha``, ``R``, new camera matrices, directions and
        types reuse it; the last :data:`_REGION_CACHE_SIZE` cameras are kept.
        """
        key = (
            type(model),
            model.vector.tobytes(),
            repr(sorted(model.options.items())),
            intrinsics,
            size,
        )
        with _REGION_LOCK:
            region = _REGIONS.get(key)
            if region is not None:
                _REGIONS.move_to_end(key)
                return region
        region = cls.trace(intrinsics, model, size)
        with _REGION_LOCK:
            _REGIONS[key] = region
            while len(_REGIONS) > _REGION_CACHE_SIZE:
                _REGIONS.popitem(last=False)
        return region

    @classmethod
    def trace(cls, intrinsics: Intrinsics, model: LensModel, size: tuple[int, int]) -> ValidRegion:
        """Undistort the image edges (one call of the model's inverse) and cut them."""
        xy, ok = model.undistort(intrinsics.normalized_from_pixels(_edge_pixels(size)))
        r = np.hypot(xy[..., 0], xy[..., 1])
        r_far = float(r.max()) * _RADIUS_MARGIN if ok.all() else math.inf
        r_valid = float(model.valid_radius(r_far))
        with np.errstate(invalid="ignore"):
            ok &= r <= r_valid
        sides = _rays(np.where(ok[..., None], xy, np.nan))
        arc = np.empty((0, 3))
        if math.isfinite(r_valid) and r_valid < r_far:
            arc = _rays(_arc_inside(intrinsics, model, size, r_valid))
        return cls(r_valid, sides, arc, intrinsics, model, size)

    def _rectangles(self, M: FloatArray) -> tuple[FloatArray, FloatArray]:
        result: tuple[FloatArray, FloatArray] = self._memoised(
            "rectangles", M, lambda: self._trace_rectangles(M)
        )
        return result

    def _trace_rectangles(self, M: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Inner and outer rectangles ``(x0, y0, x1, y1)`` of the region seen through ``M``.

        As OpenCV's icvGetRectangles: the outer one bounds every boundary
        point; the inner one is bounded by the innermost point of each side,
        then shrunk towards the principal ray until its corners are within
        the valid radius.
        """
        sides = _project(self.sides, M)
        arc = _project(self.arc, M)
        if not (np.isfinite(sides).all(axis=-1).any() or np.isfinite(arc).all(axis=-1).any()):
            raise InvalidParameterError("no part of the image is valid through this R / new camera")
        inner, outer = _side_extremes(sides)
        with np.errstate(invalid="ignore"):
            outer = np.array(
                [
                    np.nanmin([outer[0], *arc[:, 0]]),
                    np.nanmin([outer[1], *arc[:, 1]]),
                    np.nanmax([outer[2], *arc[:, 0]]),
                    np.nanmax([outer[3], *arc[:, 1]]),
                ]
            )
        inner = np.where(np.isnan(inner), outer, inner)
        inner = np.concatenate([np.maximum(inner[:2], outer[:2]), np.minimum(inner[2:], outer[2:])])
        if len(self.arc) == 0:
            return inner, outer  # the valid circle is outside the image
        centre = _project(np.array([0.0, 0.0, 1.0]), M)
        M_inv = np.linalg.inv(M)

        def within_radius(q: FloatArray) -> NDArray[np.bool_]:
            rays = _rays(q) @ M_inv.T
            with np.errstate(invalid="ignore", divide="ignore"):
                r = np.hypot(rays[..., 0], rays[..., 1]) / rays[..., 2]
            return (rays[..., 2] > 0) & (r <= self.r_valid)

        return _shrink_towards(inner, centre, within_radius), outer

    def optimal_new_camera(self, alpha: float, R: FloatArray) -> FloatArray:
        """cv2.getOptimalNewCameraMatrix's interpolation between the two rectangles."""
        inner, outer = self._rectangles(R)
        width, height = self.size

        def viewport(rect: FloatArray) -> FloatArray:
            """The camera matrix that maps ``rect`` onto the image's pixel centres."""
            fx = (width - 1) / (rect[2] - rect[0])
            fy = (height - 1) / (rect[3] - rect[1])
            return np.array([[fx, 0.0, -fx * rect[0]], [0.0, fy, -fy * rect[1]], [0.0, 0.0, 1.0]])

        return (1.0 - alpha) * viewport(inner) + alpha * viewport(outer)

    def undistort_roi(self, M: FloatArray) -> tuple[int, int, int, int]:
        """The valid rectangle of an undistort table whose output pixels are ``M`` times the ray."""
        inner, _ = self._rectangles(M)
        return _pixel_rect(inner, *self.size)

    def distort_roi(self, M: FloatArray) -> tuple[int, int, int, int]:
        result: tuple[int, int, int, int] = self._memoised(
            "distort_roi", M, lambda: self._trace_distort_roi(M)
        )
        return result

    def _trace_distort_roi(self, M: FloatArray) -> tuple[int, int, int, int]:
        """The valid rectangle of a distort table whose ideal image is ``M`` times the ray.

        The ideal image's edges are distorted into the raw image (one call of
        the forward model) and the inner rectangle taken as above.
        """
        width, height = self.size
        K, model = self.intrinsics, self.model
        rays = _rays(_edge_pixels(self.size)) @ np.linalg.inv(M).T
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = rays[..., :2] / rays[..., 2:]
            keep = (rays[..., 2] > 0) & (np.hypot(xy[..., 0], xy[..., 1]) <= self.r_valid)
        raw = K.pixels_from_normalized(model.distort(np.where(keep[..., None], xy, 0.0)))
        raw[~keep] = np.nan
        inner, _ = _side_extremes(raw)
        inner = np.where(np.isnan(inner), [0.0, 0.0, width - 1.0, height - 1.0], inner)
        inner = np.clip(inner, 0.0, [width - 1.0, height - 1.0, width - 1.0, height - 1.0])
        if len(self.arc) == 0:
            return _pixel_rect(inner, width, height)  # every raw pixel has a source

        def has_source(q: FloatArray) -> NDArray[np.bool_]:
            xy_u, ok = model.undistort(K.normalized_from_pixels(q))
            with np.errstate(invalid="ignore"):
                ok &= np.hypot(xy_u[..., 0], xy_u[..., 1]) <= self.r_valid
            return ok

        rect = _shrink_towards(inner, np.array([K.u0, K.v0]), has_source)
        return _pixel_rect(rect, width, height)


_REGION_CACHE_SIZE = 32
_REGIONS: OrderedDict[tuple[Any, ...], ValidRegion] = OrderedDict()
_REGION_LOCK = threading.Lock()

#: Parameters in [0, 1] along each image edge at which the boundary is traced.
EDGE_T = np.linspace(0.0, 1.0, _SIDE_SAMPLES)


def _edge_pixels(size: tuple[int, int]) -> FloatArray:
    """Pixels ``(4, n, 2)`` along the left, right, top and bottom edges, pixel centre to centre."""
    w1, h1 = size[0] - 1.0, size[1] - 1.0
    out = np.empty((4, len(EDGE_T), 2))
    out[0, :, 0], out[0, :, 1] = 0.0, EDGE_T * h1
    out[1, :, 0], out[1, :, 1] = w1, EDGE_T * h1
    out[2, :, 0], out[2, :, 1] = EDGE_T * w1, 0.0
    out[3, :, 0], out[3, :, 1] = EDGE_T * w1, h1
    return out


def _side_extremes(sides: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Inner and outer rectangles ``(x0, y0, x1, y1)`` of four edge curves ``(4, n, 2)``.

    The inner one is bounded by the innermost point of the left, top, right
    and bottom curves, the outer one by the outermost of all. An extreme
    between samples (a side bowing out of a strongly distorted image) is found
    by a parabola through the extreme sample and its neighbours. NaN where a
    side has no valid point.
    """
    inner = np.array(
        [
            _extreme(sides[0, :, 0], 1.0),
            _extreme(sides[2, :, 1], 1.0),
            _extreme(sides[1, :, 0], -1.0),
            _extreme(sides[3, :, 1], -1.0),
        ]
    )
    lowest = [[_extreme(sides[s, :, axis], -1.0) for s in range(4)] for axis in (0, 1)]
    highest = [[_extreme(sides[s, :, axis], 1.0) for s in range(4)] for axis in (0, 1)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN: no valid point
        outer = np.array([*np.nanmin(lowest, axis=1), *np.nanmax(highest, axis=1)])
    return inner, outer


def _extreme(values: FloatArray, sign: float) -> float:
    """The largest (sign 1) or smallest (sign -1) value of a sampled smooth curve (NaN-aware)."""
    v = sign * values
    if np.isnan(v).all():
        return math.nan
    k = int(np.nanargmax(v))
    best = float(v[k])
    if 0 < k < len(v) - 1 and np.isfinite(v[k - 1]) and np.isfinite(v[k + 1]):
        a, c = float(v[k - 1]), float(v[k + 1])
        curvature = a - 2.0 * best + c
        if curvature < 0.0:
            best -= (c - a) ** 2 / (8.0 * curvature)
    return sign * best


def _arc_inside(
    intrinsics: Intrinsics, model: LensModel, size: tuple[int, int], r_valid: float
) -> FloatArray:
    """Points ``(m, 2)`` of the circle ``r = r_valid`` whose image lies inside the image.

    Sampled uniformly in angle, plus the points where the circle crosses the
    image edges (found in three passes of 64 samples per crossing), which are
    extremes of the region.
    """

    def inside(theta: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        circle = r_valid * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        px = intrinsics.pixels_from_normalized(model.distort(circle))
        return circle, _inside(px[..., 0], px[..., 1], *size)

    theta = np.linspace(0.0, 2.0 * math.pi, _ARC_SAMPLES + 1)
    circle, ok = inside(theta)
    change = np.flatnonzero(ok[:-1] != ok[1:])
    lo, hi, lo_ok = theta[change], theta[change + 1], ok[change]
    steps = np.linspace(0.0, 1.0, 65)
    for _ in range(3):  # each pass 64 times finer: 2 pi / 720 / 64^3 rad
        t = lo[:, None] + (hi - lo)[:, None] * steps
        _, t_ok = inside(t)
        first = np.argmax(t_ok != lo_ok[:, None], axis=1)  # first sample past the crossing
        rows = np.arange(len(t))
        lo, hi = t[rows, first - 1], t[rows, first]
    crossings, _ = inside(np.where(lo_ok, lo, hi))
    return np.concatenate([circle[:-1][ok[:-1]], crossings])


def _rays(xy: FloatArray) -> FloatArray:
    return np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)


def _project(rays: FloatArray, M: FloatArray) -> FloatArray:
    """``M`` times rays ``(..., 3)``, dehomogenised to ``(..., 2)`` (NaN behind the camera)."""
    q = rays @ M.T
    with np.errstate(invalid="ignore", divide="ignore"):
        out = q[..., :2] / q[..., 2:]
    out[~(q[..., 2] > 0)] = np.nan
    return out


def _shrink_towards(
    rect: FloatArray, centre: FloatArray, inside: Callable[[FloatArray], NDArray[np.bool_]]
) -> FloatArray:
    """Shrink ``rect`` (x0, y0, x1, y1) towards ``centre`` until ``inside`` holds at its corners.

    ``inside`` describes a convex set containing ``centre`` (the valid-radius
    cone seen through a homography), so one common factor found by sampling
    each corner's segment keeps the whole rectangle inside.
    """
    corners = np.array(
        [[rect[0], rect[1]], [rect[2], rect[1]], [rect[0], rect[3]], [rect[2], rect[3]]]
    )
    lo, hi = 0.0, 1.0
    if inside(corners).all():
        return rect
    for _ in range(2):  # a coarse and a fine pass: 1/64^2 of the corner distance
        t = np.linspace(lo, hi, 65)
        q = centre + t[:, None, None] * (corners - centre)  # (65, 4, 2)
        ok = inside(q).all(axis=1)
        first_bad = int(np.argmin(ok)) if not ok.all() else len(t)
        lo, hi = float(t[max(first_bad - 1, 0)]), float(t[min(first_bad, len(t) - 1)])
    shrunk = centre + lo * (corners - centre)
    return np.array([shrunk[0, 0], shrunk[0, 1], shrunk[3, 0], shrunk[3, 1]])


def _pixel_rect(rect: FloatArray, width: int, height: int) -> tuple[int, int, int, int]:
    """The whole pixels of ``rect`` (x0, y0, x1, y1) inside the image, as (x, y, w, h)."""
    tol = INSIDE_TOLERANCE_PX
    x0 = max(math.ceil(rect[0] - tol), 0)
    y0 = max(math.ceil(rect[1] - tol), 0)
    x1 = min(math.floor(rect[2] + tol), width - 1)
    y1 = min(math.floor(rect[3] + tol), height - 1)
    if x1 < x0 or y1 < y0:
        return (0, 0, 0, 0)
    return (int(x0), int(y0), int(x1 - x0 + 1), int(y1 - y0 + 1))


# -- per-pixel sources -----------------------------------------------------------
#
# One path per kind of model, all ending in the same store (_store): fused
# numba kernels for purely radial models (the coefficient table evaluated in
# place; the closed-form inverse planned by calib.cubic.RadialInverse), and the
# model's own numpy distort / undistort for the others.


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
# Positions times 32 are clamped so that the integer position fits int16.
_FIXED_LO, _FIXED_HI = -32768.0 * _INTER_TAB, 32767.0 * _INTER_TAB


@nb.njit(cache=True, inline="always", error_model="numpy")
def _fixed_position(u: float) -> int:
    """cv2.convertMaps' rounding: the float32 value times 32 to the nearest integer."""
    t = float(np.float32(u)) * _INTER_TAB
    t = _FIXED_LO if t < _FIXED_LO else (_FIXED_HI if t > _FIXED_HI else t)
    return int(np.int32((t + _ROUND) - _ROUND))


@functools.cache
def _undistort_radial_kernel(n_seg: int, n_coeffs: int, fixed: bool) -> Callable[..., None]:
    """The fused undistort-table kernel for one shape of coefficient table.

    ``n_seg``, ``n_coeffs`` and ``fixed`` are compile-time constants of the
    returned kernel, so the segment choice (a chain of selects over the
    knots) and Horner's rule unroll, and the pixel loop vectorises; numba
    caches one compiled kernel per shape (a handful: r2r4, r1r2, piecewise
    with K segments). The knots and the coefficients (row-major) come as
    tuples: passed by value, they cannot alias the tables being written, so
    they stay in registers (as arrays they are reloaded for every pixel,
    four times slower). With ``fixed`` the kernel writes the fixed16 tables
    directly (``fixed_xy`` viewed as ``(H, 2 W)`` int16), bit for bit what
    cv2.convertMaps makes of the float32 ones, without those in between.
    """

    @nb.njit(cache=True, parallel=True, error_model="numpy")
    def kernel(
        M_inv: NDArray[np.float64],
        camera: NDArray[np.float64],
        knots: tuple[float, ...],
        coeffs: tuple[float, ...],
        r_valid: float,
        x_hi: float,
        y_hi: float,
        map_x: NDArray[np.float32],
        map_y: NDArray[np.float32],
        fixed_xy: NDArray[np.int16],
        fixed_frac: NDArray[np.uint16],
        valid: NDArray[np.bool_],
    ) -> None:
        height, width = valid.shape
        fx, skew, fy, u0, v0 = camera[0], camera[1], camera[2], camera[3], camera[4]
        r2_valid = r_valid * r_valid
        tol = INSIDE_TOLERANCE_PX
        for i in nb.prange(height):
            X0 = M_inv[0, 1] * i + M_inv[0, 2]
            Y0 = M_inv[1, 1] * i + M_inv[1, 2]
            Z0 = M_inv[2, 1] * i + M_inv[2, 2]
            for j in range(width):
                Z = Z0 + M_inv[2, 0] * j
                inv_z = 1.0 / Z
                x = (X0 + M_inv[0, 0] * j) * inv_z
                y = (Y0 + M_inv[1, 0] * j) * inv_z
                r2 = x * x + y * y
                r = math.sqrt(r2)
                # f(r): the segment's coefficients by selects (beyond the last
                # knot the last segment continues), then Horner.
                f = 0.0
                for p in range(n_coeffs - 1, -1, -1):
                    c = coeffs[p]
                    for k in range(n_seg - 1):
                        c = coeffs[(k + 1) * n_coeffs + p] if r > knots[k] else c
                    f = f * r + c
                u = fx * x * f + skew * y * f + u0
                v = fy * y * f + v0
                ok = (Z > 0.0) & (r2 <= r2_valid)
                if not fixed:
                    _store(i, j, u, v, ok, x_hi, y_hi, map_x, map_y, valid)
                    continue
                u = u if ok else OUTSIDE
                v = v if ok else OUTSIDE
                valid[i, j] = (u >= -tol) & (u <= x_hi) & (v >= -tol) & (v <= y_hi)
                iu = _fixed_position(u)
                iv = _fixed_position(v)
                fixed_xy[i, 2 * j] = iu >> _INTER_BITS
                fixed_xy[i, 2 * j + 1] = iv >> _INTER_BITS
                fixed_frac[i, j] = (iv & (_INTER_TAB - 1)) * _INTER_TAB + (iu & (_INTER_TAB - 1))

    return kernel  # type: ignore[no-any-return]


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _distort_radial_tables(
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
    """Distort tables of a piecewise-quadratic model: the planned closed-form inverse, then ``M``."""
    height, width = valid.shape
    n_seg = plan.shape[0]
    for i in nb.prange(height):
        for j in range(width):
            xd = A_inv[0, 0] * j + A_inv[0, 1] * i + A_inv[0, 2]
            yd = A_inv[1, 0] * j + A_inv[1, 1] * i + A_inv[1, 2]
            rd = math.sqrt(xd * xd + yd * yd)
            x = 0.0
            y = 0.0
            ok = rd <= rd_valid
            if ok and rd > 0.0:
                s = 0
                while s < n_seg - 1 and rd > knots_rd[s]:
                    s += 1
                r = segment_root(plan, s, rd)
                ok = not math.isnan(r)
                scale = r / rd
                x = xd * scale
                y = yd * scale
            u = 0.0
            v = 0.0
            if ok:
                w = M[2, 0] * x + M[2, 1] * y + M[2, 2]
                ok = w > 0.0
                u = (M[0, 0] * x + M[0, 1] * y + M[0, 2]) / w
                v = (M[1, 0] * x + M[1, 1] * y + M[1, 2]) / w
            _store(i, j, u, v, ok, x_hi, y_hi, map_x, map_y, valid)


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _store_tables(
    src: NDArray[np.float64],
    ok: NDArray[np.bool_],
    x_hi: float,
    y_hi: float,
    map_x: NDArray[np.float32],
    map_y: NDArray[np.float32],
    valid: NDArray[np.bool_],
) -> None:
    """Tables from sources ``(H, W, 2)`` computed elsewhere (NaN-safe)."""
    height, width = valid.shape
    for i in nb.prange(height):
        for j in range(width):
            u = src[i, j, 0]
            v = src[i, j, 1]
            good = ok[i, j] and math.isfinite(u) and math.isfinite(v)
            _store(i, j, u, v, good, x_hi, y_hi, map_x, map_y, valid)


def _fused(model: LensModel, direction: str) -> TypeGuard[RadialModel]:
    """Whether a fused kernel builds this table.

    Undistort tables need f(r) alone (a purely radial model); distort tables
    also its closed-form inverse, which the kernel has for quadratic segments.
    """
    if not (isinstance(model, RadialModel) and model.purely_radial):
        return False
    if direction == "undistort":
        return True
    return model.closed_form_inverse and model.coefficients.shape[1] == 3


def _fill_tables(
    intrinsics: Intrinsics,
    model: LensModel,
    M: FloatArray,
    size: tuple[int, int],
    r_valid: float,
    direction: str,
    map_type: str,
) -> tuple[NDArray[Any], NDArray[Any] | None, NDArray[np.bool_]]:
    """The tables ``(map1, map2, valid)`` for the output camera ``M = P R``."""
    width, height = size
    valid = np.empty((height, width), dtype=np.bool_)
    limits = (width - 1 + INSIDE_TOLERANCE_PX, height - 1 + INSIDE_TOLERANCE_PX)
    if direction == "undistort" and _fused(model, direction):
        K = intrinsics
        camera = np.array([K.alpha, K.gamma, K.beta, K.u0, K.v0])
        coeffs = model.coefficients
        fixed = map_type == "fixed16"
        kernel = _undistort_radial_kernel(coeffs.shape[0], coeffs.shape[1], fixed)
        knots = (*model.knots.tolist(), math.inf)  # never empty (one segment: no knots)
        args = (_inverse(M), camera, knots, tuple(coeffs.ravel().tolist()), r_valid, *limits)
        if fixed:
            fixed_xy = np.empty((height, width, 2), dtype=np.int16)
            fixed_frac = np.empty((height, width), dtype=np.uint16)
            rows = fixed_xy.reshape(height, 2 * width)
            kernel(*args, _NO_FLOAT, _NO_FLOAT, rows, fixed_frac, valid)
            return fixed_xy, fixed_frac, valid
        map_x, map_y, xy = _float_tables(width, height, map_type)
        kernel(*args, map_x, map_y, _NO_INT16, _NO_UINT16, valid)
    else:
        map_x, map_y, xy = _float_tables(width, height, map_type)
        store = (*limits, map_x, map_y, valid)
        if _fused(model, direction):
            # The model's closed-form inverse, planned for this table's valid
            # radius (the image's corner radius may end it before the fold).
            inverse = RadialInverse(model.knots, model.coefficients, r_valid)
            A_inv = _inverse(intrinsics.K)
            _distort_radial_tables(
                A_inv, M, inverse.plan, inverse.knots_rd, inverse.rd_valid, *store
            )
        else:
            src, ok = _numpy_sources(intrinsics, model, M, size, r_valid, direction)
            _store_tables(src, ok, *store)
    if map_type == "float32x2":
        return xy, None, valid
    if map_type == "fixed16":
        # The distort and generic paths: the same values through cv2.convertMaps.
        map1, map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        return np.asarray(map1), np.asarray(map2), valid
    return map_x, map_y, valid


def _float_tables(
    width: int, height: int, map_type: str
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """``(map_x, map_y, xy)``: for "float32x2" views of one ``(H, W, 2)`` array ``xy``."""
    if map_type == "float32x2":
        xy = np.empty((height, width, 2), dtype=np.float32)
        return xy[..., 0], xy[..., 1], xy
    map_x, map_y = (np.empty((height, width), dtype=np.float32) for _ in range(2))
    return map_x, map_y, map_x


_NO_FLOAT = np.empty((1, 1), dtype=np.float32)
_NO_INT16 = np.empty((1, 2), dtype=np.int16)
_NO_UINT16 = np.empty((1, 1), dtype=np.uint16)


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
        rays = _rays(grid) @ np.linalg.inv(M).T
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = rays[..., :2] / rays[..., 2:]
            ok = (rays[..., 2] > 0) & (np.hypot(xy[..., 0], xy[..., 1]) <= r_valid)
        src = intrinsics.pixels_from_normalized(model.distort(np.where(ok[..., None], xy, 0.0)))
        return src, ok
    xy, ok = model.undistort(intrinsics.normalized_from_pixels(grid))
    with np.errstate(invalid="ignore"):
        ok &= np.hypot(xy[..., 0], xy[..., 1]) <= r_valid
    src = _project(_rays(np.where(ok[..., None], xy, 0.0)), M)
    return src, ok


def _inside(x: FloatArray, y: FloatArray, width: int, height: int) -> NDArray[np.bool_]:
    tol = INSIDE_TOLERANCE_PX
    with np.errstate(invalid="ignore"):
        return (x >= -tol) & (x <= width - 1 + tol) & (y >= -tol) & (y <= height - 1 + tol)


# -- argument checks ---------------------------------------------------------------


def _check_size(size: object, map_type: str) -> tuple[int, int]:
    if not isinstance(size, tuple | list) or len(size) != 2:
        raise InvalidParameterError(f"size must be (width, height), got {size!r}")
    w, h = size
    for name, v in (("width", w), ("height", h)):
        if (
            isinstance(v, bool)
            or not isinstance(v, int | np.integer)
            or not 1 <= int(v) <= MAX_SIDE
        ):
            raise InvalidParameterError(
                f"size {name} must be an integer in [1, {MAX_SIDE}], got {v!r}"
            )
    return int(w), int(h)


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
