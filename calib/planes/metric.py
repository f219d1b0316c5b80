"""Metric maps: ``cv2.remap`` tables that turn a raw image into a top view of a plane.

Output pixel ``(c, r)`` shows the plane point ``(X0 + c s, Y0 + r s)`` for
``mm_per_pixel`` s and the region ``(X0, Y0, X1, Y1)`` (mm, the plane's frame); the
output is ``round((X1 - X0) / s)`` wide and ``round((Y1 - Y0) / s)`` high. The tables
have the layouts and the valid mask of :func:`calib.maps.build_maps`
(:class:`calib.maps.RemapTables`, docs/conventions.md): an entry with no source (the
plane point behind the camera or beyond the lens's valid field) is
:data:`calib.maps.OUTSIDE`, and ``valid`` says which entries sample inside the image.
``camera_matrix`` is the output's pixel-to-plane matrix ``[[s, 0, X0], [0, s, Y0],
[0, 0, 1]]`` (mm), and ``roi`` a rectangle of the output in which every entry is valid.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray
from calib.errors import InputTooLargeError, InvalidInputError, InvalidParameterError
from calib.jsonread import shown
from calib.maps.kernels import float32_limits, store_tables
from calib.maps.remap import remap_image
from calib.maps.tables import MAP_TYPES, MAX_SIDE, MapType, RemapTables
from calib.planes.geometry import pixels_of_rays
from calib.planes.measure import check_plane
from calib.planes.plane import Plane
from calib.profiles.profile import Profile

#: The default bound of a metric map (width x height): the service's default
#: ``UNDISTORT_MAX_MAP_PIXELS`` (33.5 MP), so a mistyped scale (0.001 mm per pixel)
#: is refused before gigabytes are allocated.
MAX_METRIC_PIXELS = 32 * 2**20

#: Output rows computed at once (bounds the memory of the float64 sources).
_BAND_PIXELS = 1 << 18

Region = tuple[float, float, float, float]


def metric_size(
    mm_per_pixel: float, region: ArrayLike, max_pixels: int = MAX_METRIC_PIXELS
) -> tuple[int, int]:
    """``(width, height)`` of the metric map of ``region`` at ``mm_per_pixel``.

    Raises:
        InvalidParameterError: ``mm_per_pixel`` not a finite number > 0, a region that is
            not four finite numbers with X1 > X0 and Y1 > Y0, or one under a pixel.
        InputTooLargeError: a map wider or higher than :data:`calib.maps.MAX_SIDE` or of
            more than ``max_pixels`` pixels, naming the limit.
    """
    s = _scale(mm_per_pixel)
    x0, y0, x1, y1 = checked_region(region)
    w, h = (x1 - x0) / s, (y1 - y0) / s
    if not (w < 1e15 and h < 1e15):
        raise InputTooLargeError(f"a metric map of {w:.3g} x {h:.3g} pixels is over any limit")
    width, height = round(w), round(h)
    if width < 1 or height < 1:
        raise InvalidParameterError(
            f"the region {x1 - x0:g} x {y1 - y0:g} mm at {s:g} mm per pixel is under one pixel "
            f"({w:.3g} x {h:.3g})"
        )
    if max(width, height) > MAX_SIDE or width * height > max_pixels:
        raise InputTooLargeError(
            f"a metric map of {width}x{height} pixels ({width * height} pixels) is over the limit "
            f"of {max_pixels} pixels and {MAX_SIDE} a side: a larger mm_per_pixel or a smaller "
            "region"
        )
    return width, height


def checked_region(region: ArrayLike) -> Region:
    """``(X0, Y0, X1, Y1)`` as four finite floats with ``X1 > X0``, ``Y1 > Y0``.

    Raises:
        InvalidParameterError: anything else, naming the region.
    """
    try:
        values = [float(v) for v in np.asarray(region, dtype=np.float64).reshape(-1)]
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"region must be four numbers X0, Y0, X1, Y1, got {region!r}"
        ) from exc
    if len(values) != 4 or not all(math.isfinite(v) and abs(v) <= 1e9 for v in values):
        raise InvalidParameterError(
            f"region must be four finite numbers X0, Y0, X1, Y1 (mm), got {region!r}"
        )
    x0, y0, x1, y1 = values
    if not (x1 > x0 and y1 > y0):
        raise InvalidParameterError(
            f"region must have X1 > X0 and Y1 > Y0 (an empty or inverted rectangle), got {values}"
        )
    return x0, y0, x1, y1


def metric_maps(
    profile: Profile,
    plane: Plane,
    mm_per_pixel: float,
    region: ArrayLike,
    map_type: MapType = "float32",
    *,
    valid: bool = True,
    max_pixels: int = MAX_METRIC_PIXELS,
) -> RemapTables[Any]:
    """``cv2.remap`` tables from a raw image to the top view of a region of the plane.

    Args:
        profile: the camera's profile.
        plane: the measurement plane.
        mm_per_pixel: the output's scale s (> 0).
        region: ``(X0, Y0, X1, Y1)`` mm in the plane's frame.
        map_type: ``"float32"``, ``"float32x2"`` or ``"fixed16"`` (as :func:`calib.maps.build_maps`).
        valid: False: no mask (``valid`` None), as ``build_maps(..., valid=False)``.
        max_pixels: the largest map (width x height) built.

    Returns:
        :class:`calib.maps.RemapTables` of the raw image size's sources, the output
        ``round((X1 - X0) / s)`` x ``round((Y1 - Y0) / s)``.

    Raises:
        InvalidParameterError: s <= 0, an empty or inverted region, a bad map type.
        InputTooLargeError: over ``max_pixels`` or :data:`calib.maps.MAX_SIDE` a side.
        InvalidInputError: a plane of another image size than the profile's.

    Example:
        >>> from calib.camera import Intrinsics
        >>> from calib.models import make_model
        >>> from calib.planes.estimate import estimate_plane
        >>> from calib.points import project_points
        >>> from calib.targets import make_target
        >>> profile = Profile(Intrinsics(560, 0, 560, 319.5, 239.5), make_model("r2r4"), (640, 480))
        >>> board = make_target("chessboard", "9x6", 25.0).object_points()
        >>> seen = project_points(board, [0.3, 0.1, 0], [-100, -60, 400], profile.intrinsics, profile.model)
        >>> plane = estimate_plane(profile, board, seen)
        >>> tables = metric_maps(profile, plane, 0.5, (-25, -25, 225, 150))
        >>> tables.map1.shape, bool(tables.valid.any())
        ((350, 500), True)
    """
    check_plane(profile, plane)
    if map_type not in MAP_TYPES:
        raise InvalidParameterError(f"map_type must be one of {list(MAP_TYPES)}, got {map_type!r}")
    width, height = metric_size(mm_per_pixel, region, max_pixels)
    s = float(mm_per_pixel)
    x0, y0, _, _ = checked_region(region)
    map_x = np.empty((height, width), np.float32)
    map_y = np.empty((height, width), np.float32)
    mask = np.empty((height, width), np.bool_)
    limits = float32_limits(*profile.image_size)
    R, t = plane.rotation, plane.tvec
    # the camera-frame ray of plane point (X, Y) is X R[:, 0] + Y R[:, 1] + t
    along_x = (x0 + s * np.arange(width, dtype=np.float64))[:, None] * R[:, 0]
    rows = max(1, _BAND_PIXELS // width)
    for r0 in range(0, height, rows):
        r1 = min(height, r0 + rows)
        along_y = (y0 + s * np.arange(r0, r1, dtype=np.float64))[:, None] * R[:, 1] + t
        rays = along_x[None, :, :] + along_y[:, None, :]
        src, ok = pixels_of_rays(profile.intrinsics, profile.model, rays)
        band = (map_x[r0:r1], map_y[r0:r1], mask[r0:r1])
        store_tables(0, r1 - r0, src, ok, *limits, *band)
    matrix = np.array([[s, 0.0, x0], [0.0, s, y0], [0.0, 0.0, 1.0]])
    map1, map2 = _layout(map_x, map_y, map_type)
    return RemapTables(map1, map2, matrix, valid_rectangle(mask), mask if valid else None)


def metric_image(
    profile: Profile,
    plane: Plane,
    image: NDArray[Any],
    mm_per_pixel: float,
    region: ArrayLike,
    *,
    interpolation: int = cv2.INTER_LINEAR,
    border_mode: int = cv2.BORDER_CONSTANT,
    border_value: float = 0.0,
    max_pixels: int = MAX_METRIC_PIXELS,
) -> NDArray[Any]:
    """The top view of a region of the plane from a raw image (:func:`metric_maps`, then remap).

    Args:
        profile: the camera's profile.
        plane: the measurement plane.
        image: the raw image, the profile's size, ``(H, W)`` or ``(H, W, C)``, uint8,
            uint16 or float32.
        mm_per_pixel: the output's scale s (> 0).
        region: ``(X0, Y0, X1, Y1)`` mm in the plane's frame.
        interpolation: a ``cv2.INTER_*`` flag (default linear).
        border_mode: a ``cv2.BORDER_*`` flag (default constant).
        border_value: the value of border pixels for ``BORDER_CONSTANT``.
        max_pixels: the largest map built.

    Returns:
        ``(height, width[, C])`` of the image's dtype; pixels with no source are border.

    Raises:
        InvalidInputError: an image of another size than the profile's.
        InvalidParameterError, InputTooLargeError: as :func:`metric_maps`.
    """
    shape: tuple[int, ...] = tuple(getattr(image, "shape", ()))
    if len(shape) >= 2 and (shape[1], shape[0]) != tuple(profile.image_size):
        raise InvalidInputError(
            f"the image is {shape[1]}x{shape[0]} but the profile and plane are of "
            f"{profile.width}x{profile.height} images"
        )
    tables = metric_maps(profile, plane, mm_per_pixel, region, valid=False, max_pixels=max_pixels)
    return remap_image(image, tables, interpolation, border_mode, border_value)


def plane_change(old: Plane, new: Plane, region: ArrayLike | None = None) -> dict[str, Any]:
    """How far a plane moved between two estimates (e.g. two profile versions), in mm.

    The corners of ``region`` (default the old plane's target extent, :attr:`Plane.extent`)
    are placed in the camera frame by each plane; their displacement is reported
    per corner, with its part along the old plane's normal.

    Returns:
        ``{"region", "corners" [[X, Y]...], "displacement_mm" [[dx, dy, dz]...] (camera
        frame), "distance_mm" [...], "normal_mm" [...], "max_mm", "rotation_deg",
        "distance_change_mm"}``.
    """
    box = old.extent if region is None else checked_region(region)
    x0, y0, x1, y1 = box
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])

    def placed(p: Plane) -> FloatArray:
        out: FloatArray = corners @ p.rotation.T + p.tvec
        return out

    delta = placed(new) - placed(old)
    distance = np.linalg.norm(delta, axis=1)
    cos = float(np.clip(old.normal @ new.normal, -1.0, 1.0))
    return {
        "region": list(box),
        "corners": corners[:, :2].tolist(),
        "displacement_mm": delta.tolist(),
        "distance_mm": distance.tolist(),
        "normal_mm": (delta @ old.normal).tolist(),
        "max_mm": float(distance.max()),
        "rotation_deg": math.degrees(math.acos(cos)),
        "distance_change_mm": new.distance_mm - old.distance_mm,
    }


def valid_rectangle(mask: NDArray[np.bool_]) -> tuple[int, int, int, int]:
    """``(x, y, w, h)``: a rectangle of ``mask`` that is True throughout, ``(0, 0, 0, 0)`` if none.

    From the bounding box of the True entries, the edge with the largest share of
    False entries is dropped until none is left (counts from the integral image): the
    largest rectangle for the convex valid regions a plane gives, not for every mask.
    """
    ys, xs = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    if not len(ys):
        return 0, 0, 0, 0
    bad = cv2.integral((~mask).astype(np.uint8), sdepth=cv2.CV_64F)

    def count(a: int, b: int, c: int, d: int) -> float:  # False entries in rows [a, b), cols [c, d)
        return float(bad[b, d] - bad[a, d] - bad[b, c] + bad[a, c])

    top, bottom, left, right = int(ys[0]), int(ys[-1]) + 1, int(xs[0]), int(xs[-1]) + 1
    while top < bottom and left < right and count(top, bottom, left, right) > 0:
        w, h = right - left, bottom - top
        edges = {
            "top": count(top, top + 1, left, right) / w,
            "bottom": count(bottom - 1, bottom, left, right) / w,
            "left": count(top, bottom, left, left + 1) / h,
            "right": count(top, bottom, right - 1, right) / h,
        }
        worst = max(edges, key=lambda k: edges[k])
        if worst == "top":
            top += 1
        elif worst == "bottom":
            bottom -= 1
        elif worst == "left":
            left += 1
        else:
            right -= 1
    if top >= bottom or left >= right:
        return 0, 0, 0, 0
    return left, top, right - left, bottom - top


def _scale(mm_per_pixel: object) -> float:
    try:
        s = float(mm_per_pixel)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            f"mm_per_pixel must be a number > 0, got {mm_per_pixel!r}"
        ) from exc
    if not (math.isfinite(s) and s > 0):
        raise InvalidParameterError(
            f"mm_per_pixel must be a finite number > 0, got {mm_per_pixel!r}"
        )
    return s


def _layout(
    map_x: NDArray[np.float32], map_y: NDArray[np.float32], map_type: str
) -> tuple[NDArray[Any], NDArray[Any] | None]:
    """The float32 tables in the layout of ``map_type`` (as :class:`calib.maps.RemapTables`)."""
    if map_type == "float32x2":
        return np.stack([map_x, map_y], axis=-1), None
    if map_type == "fixed16":
        m1, m2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        return m1, m2
    return map_x, map_y


def parse_region(text: object) -> Region:
    """``"X0,Y0,X1,Y1"`` (mm) as a region: the one grammar of a region as text (CLI, HTTP).

    Raises:
        InvalidParameterError: not four comma-separated finite numbers with X1 > X0 and
            Y1 > Y0, naming the text.

    Example:
        >>> parse_region("-10,0,250.5,160")
        (-10.0, 0.0, 250.5, 160.0)
    """
    parts = text.split(",") if isinstance(text, str) and len(text) <= 200 else []
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 4:
        raise InvalidParameterError(
            f"region must be four numbers X0,Y0,X1,Y1 (mm), got {shown(text)}"
        )
    return checked_region(values)
