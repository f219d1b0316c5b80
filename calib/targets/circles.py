"""Circle grids: OpenCV's symmetric and asymmetric grids, found by ``cv2.findCirclesGrid``.

- ``circles``: a symmetric grid, centre (i, j) at ``(i s, j s, 0)``.
- ``acircles``: OpenCV's asymmetric grid, centre (j, i) at ``((2 j + i mod 2) s, i s, 0)``
  (``s`` is OpenCV's spacing).

The blob detector's area limits follow the image size; grids must be fully visible.
On images of :data:`calib.targets.coarse.FULL_SIDE` px and more the grid is found on
a reduced copy first, then by the same OpenCV search on the full-size pixels of its
bounding box (grown by a spacing): the same centres, without the blob detector's
passes over the rest of the image.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.targets.base import Detection, IntArray, Target
from calib.targets.coarse import board_crop, reduced, reduction, to_full
from calib.targets.images import gray_input

#: Circle blobs: the smallest area (px^2) a circle may have, and the largest as a
#: fraction of the image area.
MIN_CIRCLE_AREA = 12.0


MAX_CIRCLE_AREA_FRACTION = 0.05


def blob_detector(image_size: tuple[int, int]) -> Any:
    """The ``cv2.SimpleBlobDetector`` of circle grids in images of ``(width, height)``.

    Blobs of :data:`MIN_CIRCLE_AREA` px^2 up to :data:`MAX_CIRCLE_AREA_FRACTION` of the
    image (OpenCV's default limit, 5000 px^2, misses the circles of a near grid).
    """
    params = cv2.SimpleBlobDetector.Params()
    params.minArea = MIN_CIRCLE_AREA
    params.maxArea = MAX_CIRCLE_AREA_FRACTION * image_size[0] * image_size[1]
    params.minDistBetweenBlobs = 2.0
    return cv2.SimpleBlobDetector.create(params)


class CircleGridTarget(Target):
    """Circle grids found by ``cv2.findCirclesGrid``; dark circles on white."""

    counts = "circles"
    flags: ClassVar[int]
    #: Circle radius as a fraction of the spacing (for drawing).
    radius: ClassVar[float]

    def detect(self, image: NDArray[Any], name: str = "") -> Detection:
        gray = gray_input(image, name)
        h, w = gray.shape
        scale = reduction((w, h))
        if scale is not None:
            found_crop = self._detect_in_crop(gray, scale)
            if found_crop is not None:
                return self._grid(name, (int(w), int(h)), True, found_crop)
        found, centres = cv2.findCirclesGrid(
            gray, self.pattern, flags=self.flags, blobDetector=blob_detector((w, h))
        )
        return self._grid(name, (int(w), int(h)), bool(found), centres)

    def _detect_in_crop(self, gray: NDArray[np.uint8], scale: float) -> FloatArray | None:
        """The grid found on a reduced copy, then at full size in its bounding box only.

        The full-size search is OpenCV's own on the pixels around the grid (the same
        centres as on the whole image), its blob area limits those of the whole image.
        """
        h, w = gray.shape
        small = reduced(gray, scale)
        found, centres = cv2.findCirclesGrid(
            small,
            self.pattern,
            flags=self.flags,
            blobDetector=blob_detector((small.shape[1], small.shape[0])),
        )
        if not found:
            return None
        approx = to_full(centres, small.shape, gray.shape)
        spacing = float(np.median(np.linalg.norm(np.diff(approx, axis=0), axis=1)))
        x0, y0, x1, y1 = board_crop(approx, spacing, gray.shape)
        found, centres = cv2.findCirclesGrid(
            np.ascontiguousarray(gray[y0:y1, x0:x1]),
            self.pattern,
            flags=self.flags,
            blobDetector=blob_detector((w, h)),
        )
        if not found:
            return None
        return np.asarray(centres, np.float64).reshape(-1, 2) + np.array([x0, y0], np.float64)

    #: 0 for a symmetric grid; 1 where every other row is shifted by one spacing and the
    #: columns are two spacings apart (OpenCV's asymmetric grid).
    stagger: ClassVar[int]

    def column_spacings(self, i: IntArray, j: IntArray) -> IntArray:
        """X of centre (row i, column j) in spacings (its y is ``i`` spacings)."""
        return (1 + self.stagger) * j + self.stagger * (i % 2)

    def object_points(self) -> FloatArray:
        cols, rows = self.pattern
        i, j = (a.ravel() for a in np.mgrid[0:rows, 0:cols])
        s = self.square_size
        return np.stack([self.column_spacings(i, j) * s, i * s, np.zeros(len(i))], axis=1).astype(
            np.float64
        )

    def draw(self, pixels_per_unit: float) -> tuple[NDArray[np.uint8], float]:
        ppu = float(pixels_per_unit)
        pts = self.object_points()[:, :2]
        margin = self.square_size
        w = math.ceil(ppu * (pts[:, 0].max() + 2 * margin))
        h = math.ceil(ppu * (pts[:, 1].max() + 2 * margin))
        image = np.full((h, w), 255, np.uint8)
        shift = 8  # sub-pixel centres and radius: 1/256 px
        r = round(self.radius * self.square_size * ppu * 2**shift)
        for x, y in pts:
            # Target point (x, y) is at pixel (x + margin) ppu - 0.5 (pixel-centre origin).
            cx = round(((x + margin) * ppu - 0.5) * 2**shift)
            cy = round(((y + margin) * ppu - 0.5) * 2**shift)
            cv2.circle(image, (cx, cy), r, 0, -1, cv2.LINE_AA, shift)
        return image, margin


class CirclesTarget(CircleGridTarget):
    """A symmetric circle grid: centre (i, j) at ``(j s, i s, 0)``, row i, column j."""

    kind = "circles"
    flags = cv2.CALIB_CB_SYMMETRIC_GRID
    radius = 0.3
    stagger = 0


class AsymmetricCirclesTarget(CircleGridTarget):
    """OpenCV's asymmetric circle grid: centre (i, j) at ``((2 j + i mod 2) s, i s, 0)``."""

    kind = "acircles"
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID
    radius = 0.35
    stagger = 1
