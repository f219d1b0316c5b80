"""Chessboards: inner corners found by OpenCV's detectors.

Up to :data:`calib.targets.coarse.FULL_SIDE` px: ``cv2.findChessboardCornersSB``
with EXHAUSTIVE | ACCURACY, falling back to ``cv2.findChessboardCorners`` refined by
``cv2.cornerSubPix``. Larger images coarse to fine (:mod:`calib.targets.coarse`): the
board is found on a reduced copy (``cv2.findChessboardCorners``, then the sector
detector), each corner refined at full resolution in a window of a third of its
local square (:func:`calib.targets.coarse.refine_corners`); a board not found on
the reduced copy is searched at full size as on a small image. Corner (i, j) is at
``(i s, j s, 0)``, row by row, columns varying fastest. Must be fully visible.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.targets.base import SUBPIX_CRITERIA, Detection, Target, _subpix_window, board_points
from calib.targets.coarse import reduced, reduction, refine_corners, to_full
from calib.targets.images import gray_input

#: Flags of the primary chessboard detector (sector based, sub-pixel accurate by itself).
SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY


#: Flags of the sector detector on a reduced image (the corners are refined at full size).
COARSE_SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_NORMALIZE_IMAGE


#: Flags of the fallback chessboard detector.
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE


class ChessboardTarget(Target):
    """A chessboard; ``pattern`` counts inner corners."""

    kind = "chessboard"
    counts = "inner corners"

    def object_points(self) -> FloatArray:
        return board_points(self.pattern, self.square_size)

    def turns(self) -> tuple[int, ...]:
        """The grid's turns that keep the squares' colours too.

        Square (a, b) goes to (C - a, R - b) under a half turn (C x R inner corners),
        the same colour when C + R is even; to (b, C - a) under a quarter turn of a
        square board, the same colour when C is even.
        """
        cols, rows = self.pattern
        keep = {180: (cols + rows) % 2 == 0, 90: cols % 2 == 0, 270: cols % 2 == 0}
        return tuple(t for t in super().turns() if keep[t])

    def detect(self, image: NDArray[Any], name: str = "") -> Detection:
        gray = gray_input(image, name)
        size = (int(gray.shape[1]), int(gray.shape[0]))
        cols, rows = self.pattern
        scale = reduction(size)
        if scale is not None:
            small = reduced(gray, scale)
            coarse = self._find_reduced(small)
            if coarse is not None:
                approx = to_full(coarse, small.shape, gray.shape)
                return self._grid(name, size, True, refine_corners(gray, approx, self.pattern))
        found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=SB_FLAGS)
        if not found:
            found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=CLASSIC_FLAGS)
            if found:
                corners = cv2.cornerSubPix(
                    gray, corners, _subpix_window(corners, cols), (-1, -1), SUBPIX_CRITERIA
                )
        return self._grid(name, size, bool(found), corners)

    def _find_reduced(self, small: NDArray[np.uint8]) -> Any:
        """The board's corners on a reduced image (its pixels), or None.

        The classic detector first (fast on a small image), then the sector detector.
        """
        found, corners = cv2.findChessboardCorners(small, self.pattern, flags=CLASSIC_FLAGS)
        if not found:
            found, corners = cv2.findChessboardCornersSB(small, self.pattern, flags=COARSE_SB_FLAGS)
        return corners if found else None

    def draw(self, pixels_per_unit: float) -> tuple[NDArray[np.uint8], float]:
        cols, rows = self.pattern
        ppu, s = float(pixels_per_unit), self.square_size
        margin = 2.0 * s  # the board's outer edge is at -s; one square of white beyond
        side = round(ppu * s)
        image = np.full((round(ppu * (rows + 3) * s), round(ppu * (cols + 3) * s)), 255, np.uint8)
        # Square (a, b) spans [(a - 1) s, a s) x [(b - 1) s, b s), so inner corner (0, 0)
        # is at (0, 0); it is dark when a + b is even (as render_chessboards drew it).
        for b in range(rows + 1):
            for a in range(cols + 1):
                if (a + b) % 2 == 0:
                    image[(b + 1) * side : (b + 2) * side, (a + 1) * side : (a + 2) * side] = 0
        return image, margin
