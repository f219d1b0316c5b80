"""The valid region of a camera: which output pixels of a remap table have a trustworthy source.

The raw image's pre-image within the model's valid radius (model.md section
4), traced on its boundary once per camera (intrinsics, model and size) and
kept, with its rectangles per output camera matrix: the new camera matrix for
``alpha`` (the meaning of ``cv2.getOptimalNewCameraMatrix``, but from the exact
inverse cut at the valid radius, so a lens whose ``r f(r)`` turns over inside
the image never folds the corners back in) and the ROIs of undistort and
distort tables. :mod:`calib.maps` builds the tables on top of it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.cache import BoundedLRU
from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidParameterError
from calib.models.base import LensModel
from calib.projections.perspective import homogeneous, project

#: A source this close outside the image (pixels) still counts as inside: it is
#: the accuracy the tables are specified to, and cv2.remap blends it with the
#: border at a weight below that.
INSIDE_TOLERANCE_PX = 1e-3


#: Samples per image edge when tracing the valid region's boundary (OpenCV
#: uses 9): about 2 px apart on a 1920 px edge, so a parabola through the
#: extreme sample and its neighbours finds a side's extreme to ~1e-5 px.
_SIDE_SAMPLES = 1025


_ARC_SAMPLES = 720


#: The largest field of any table (degrees from the raw camera's axis): a
#: perspective image of a wider field is unbounded (90 degrees is at infinity),
#: so the valid region, ``alpha`` and every table stop here, also for
#: wide-angle lenses whose raw image reaches 90 degrees or beyond (docs/maps.md,
#: "Wide-angle lenses"). There a perspective image already stretches an
#: equidistant lens's raw image 1 / cos^2(80 deg) = 33 times radially.
LARGEST_FIELD_DEG = 80.0


#: :data:`LARGEST_FIELD_DEG` as a perspective radius (normalized units).
R_LARGEST = math.tan(math.radians(LARGEST_FIELD_DEG))


#: The image's farthest corner radius is widened by this factor before it caps
#: the valid radius: the cap only has to keep far-off table entries finite.
_RADIUS_MARGIN = 1.01


@dataclass(frozen=True)
class ValidRegion:
    """The raw image's pre-image within the valid radius, traced on its boundary.

    Attributes:
        r_valid: the valid radius (normalized units): ``model.valid_radius`` up
            to the undistorted radius of the image's farthest boundary point,
            and at most :data:`R_LARGEST` (the largest field of a table).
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
        region, _ = _REGIONS.get_or_build(key, lambda: cls.trace(intrinsics, model, size))
        return region

    @classmethod
    def trace(cls, intrinsics: Intrinsics, model: LensModel, size: tuple[int, int]) -> ValidRegion:
        """Undistort the image edges (one call of the model's inverse) and cut them."""
        xy, ok = model.undistort(intrinsics.normalized_from_pixels(_edge_pixels(size)))
        r = np.hypot(xy[..., 0], xy[..., 1])
        r_far = float(r.max()) * _RADIUS_MARGIN if ok.all() else math.inf
        r_valid = min(float(model.valid_radius(r_far)), R_LARGEST)
        with np.errstate(invalid="ignore"):
            ok &= r <= r_valid
        sides = homogeneous(np.where(ok[..., None], xy, np.nan))
        arc = np.empty((0, 3))
        if math.isfinite(r_valid) and r_valid < r_far:
            arc = homogeneous(_arc_inside(intrinsics, model, size, r_valid))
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
        sides = project(self.sides, M)
        arc = project(self.arc, M)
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
        centre = project(np.array([0.0, 0.0, 1.0]), M)
        M_inv = np.linalg.inv(M)

        def within_radius(q: FloatArray) -> NDArray[np.bool_]:
            rays = homogeneous(q) @ M_inv.T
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
        rays = homogeneous(_edge_pixels(self.size)) @ np.linalg.inv(M).T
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


_REGIONS: BoundedLRU[ValidRegion] = BoundedLRU(_REGION_CACHE_SIZE)


#: Parameters in [0, 1] along each image edge at which the boundary is traced.
EDGE_T = np.linspace(0.0, 1.0, _SIDE_SAMPLES)


def image_corners(size: tuple[int, int]) -> FloatArray:
    """The four outer corners ``(4, 2)`` of a ``(width, height)`` image (pixel-centre origin)."""
    w, h = size
    return np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])


def corner_radius(intrinsics: Intrinsics, model: LensModel, size: tuple[int, int]) -> float:
    """The undistorted radius of the image's farthest corner (model.md section 4).

    NaN when a corner has no pre-image under ``model`` (the lens turns over
    before the corner): then no radius reaches it.
    """
    xy, ok = model.undistort(intrinsics.normalized_from_pixels(image_corners(size)))
    if not ok.all():
        return math.nan
    return float(np.max(np.hypot(xy[:, 0], xy[:, 1])))


def distorted_corner_radius(intrinsics: Intrinsics, size: tuple[int, int]) -> float:
    """The distorted normalized radius of the image's farthest corner (no lens model needed)."""
    xy = intrinsics.normalized_from_pixels(image_corners(size))
    return float(np.max(np.hypot(xy[:, 0], xy[:, 1])))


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
        return circle, inside_image(px[..., 0], px[..., 1], *size)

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


def inside_image(x: FloatArray, y: FloatArray, width: int, height: int) -> NDArray[np.bool_]:
    """Whether pixels lie inside a ``width`` x ``height`` image, to :data:`INSIDE_TOLERANCE_PX`."""
    tol = INSIDE_TOLERANCE_PX
    with np.errstate(invalid="ignore"):
        return (x >= -tol) & (x <= width - 1 + tol) & (y >= -tol) & (y <= height - 1 + tol)
