"""Measurement planes: measuring in millimetres on a plane a camera looks at.

- :mod:`calib.planes.plane`: :class:`Plane` (a camera's plane, JSON-ready) and
  :class:`PlanePoints` (points measured on it);
- :mod:`calib.planes.estimate`: :func:`estimate_plane`, the plane's pose from one view of
  a target lying on it, the profile held (and :func:`refit_plane` with another profile);
- :mod:`calib.planes.measure`: :func:`pixels_to_plane` and :func:`plane_to_pixels`, with
  the 1 sigma of every point in mm (or px), and :func:`lengths_on_plane` (distances with theirs);
- :mod:`calib.planes.metric`: :func:`metric_maps` and :func:`metric_image` (a top view of
  the plane at a chosen scale) and :func:`plane_change`;
- :mod:`calib.planes.geometry`: the projection through the lens's ray interface and its
  derivatives.

docs/planes.md says how it is computed and what the sigma covers.
"""

from calib.errors import PLANE_ERROR_REASONS, PlaneError
from calib.planes.estimate import (
    DEFAULT_PLANE_MAX_RMS,
    MIN_PLANE_POINTS,
    estimate_plane,
    orientation_ambiguity,
    refit_plane,
)
from calib.planes.measure import (
    DEFAULT_SOURCES,
    SOURCES,
    check_plane,
    lengths_on_plane,
    mm_per_pixel,
    pixels_to_plane,
    plane_to_pixels,
)
from calib.planes.metric import (
    MAX_METRIC_PIXELS,
    checked_region,
    metric_image,
    metric_maps,
    metric_size,
    parse_region,
    plane_change,
)
from calib.planes.plane import PLANE_FORMAT, Plane, PlaneLengths, PlanePoints

__all__ = [
    "DEFAULT_PLANE_MAX_RMS",
    "DEFAULT_SOURCES",
    "MAX_METRIC_PIXELS",
    "MIN_PLANE_POINTS",
    "PLANE_ERROR_REASONS",
    "PLANE_FORMAT",
    "SOURCES",
    "Plane",
    "PlaneError",
    "PlaneLengths",
    "PlanePoints",
    "check_plane",
    "checked_region",
    "estimate_plane",
    "lengths_on_plane",
    "metric_image",
    "metric_maps",
    "metric_size",
    "mm_per_pixel",
    "orientation_ambiguity",
    "parse_region",
    "pixels_to_plane",
    "plane_change",
    "plane_to_pixels",
    "refit_plane",
]
