"""Remap look-up tables for ``cv2.remap``, corrected and distorted images.

- :mod:`calib.maps.tables`: :func:`build_maps` and :class:`RemapTables` (both directions,
  every map type of ``cv2.remap``), the new camera matrix of ``alpha``;
- :mod:`calib.maps.remap`: :func:`remap_image`, :func:`undistort_image`, :func:`distort_image`;
- :mod:`calib.maps.kernels`: the compiled table kernels and :data:`OUTSIDE`;
- :mod:`calib.maps.region`: the valid region of a camera (model.md section 4);
- :mod:`calib.maps.pool`: the memory of dropped tables, handed out again.
"""

from calib.maps.kernels import OUTSIDE
from calib.maps.pool import TABLE_POOL
from calib.maps.region import INSIDE_TOLERANCE_PX, ValidRegion
from calib.maps.remap import INTERPOLATIONS, distort_image, remap_image, undistort_image
from calib.maps.tables import (
    DIRECTIONS,
    MAP_TYPES,
    MAX_SIDE,
    Direction,
    MapType,
    RemapTables,
    build_maps,
    optimal_new_camera,
)

__all__ = [
    "DIRECTIONS",
    "INSIDE_TOLERANCE_PX",
    "INTERPOLATIONS",
    "MAP_TYPES",
    "MAX_SIDE",
    "OUTSIDE",
    "TABLE_POOL",
    "Direction",
    "MapType",
    "RemapTables",
    "ValidRegion",
    "build_maps",
    "distort_image",
    "optimal_new_camera",
    "remap_image",
    "undistort_image",
]
