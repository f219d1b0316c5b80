"""Coarse to fine: find a target on a reduced image, refine its points at full resolution.

A detector's cost grows with the pixels it searches; on a 5-20 Mpx image most of
them show no target. Here the target is found on a copy whose long side is about
:data:`COARSE_SIDE` pixels (``cv2.INTER_AREA``: the mean over each pixel's
footprint), its points are taken back to full-resolution pixels, and each point is
refined at full resolution in a window around it (:func:`refine_corners`), so the
refinement's cost grows with the number of points, not the pixels. Images whose
long side is below :data:`FULL_SIDE` are searched at full size as before.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.targets.base import SUBPIX_CRITERIA

#: Long side (px) of the reduced image a target is searched on.
COARSE_SIDE = 1024

#: Images with a long side below this are searched at full size (a reduction by
#: less than 1.5 saves little and loses detail).
FULL_SIDE = 1536

#: Gaussian smoothing (px, full resolution) of each corner's neighbourhood before
#: cornerSubPix: averages the pixel noise the gradients see; the corner of a
#: chessboard (a saddle) does not move under a symmetric blur.
SMOOTHING_SIGMA = 1.5

#: Largest half-window of the full-resolution refinement (px): beyond it a window
#: adds cost and sees more of the lens's curvature, not more accuracy.
MAX_HALF_WINDOW = 30


def reduction(image_size: tuple[int, int]) -> float | None:
    """The scale (< 1) of the reduced search image, or None to search at full size."""
    side = max(image_size)
    return None if side < FULL_SIDE else COARSE_SIDE / side


def reduced(gray: NDArray[np.uint8], scale: float) -> NDArray[np.uint8]:
    """``gray`` resized by ``scale`` (area averaging)."""
    h, w = gray.shape
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return np.asarray(cv2.resize(gray, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)


def to_full(points: Any, small_shape: tuple[int, ...], full_shape: tuple[int, ...]) -> FloatArray:
    """Pixels of the reduced image as pixels of the full one (pixel-centre origin)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    sx = full_shape[1] / small_shape[1]
    sy = full_shape[0] / small_shape[0]
    full: FloatArray = (pts + 0.5) * np.array([sx, sy]) - 0.5
    return full


def grid_spacing(corners: FloatArray, pattern: tuple[int, int]) -> FloatArray:
    """Per point of a ``(columns, rows)`` grid: the distance to its nearest grid neighbour."""
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    near = np.full((rows, cols), np.inf)
    across = np.linalg.norm(np.diff(grid, axis=1), axis=2)  # (rows, cols - 1)
    down = np.linalg.norm(np.diff(grid, axis=0), axis=2)  # (rows - 1, cols)
    near[:, :-1] = np.minimum(near[:, :-1], across)
    near[:, 1:] = np.minimum(near[:, 1:], across)
    near[:-1, :] = np.minimum(near[:-1, :], down)
    near[1:, :] = np.minimum(near[1:, :], down)
    return near.ravel()


def refine_corners(
    gray: NDArray[np.uint8], corners: FloatArray, pattern: tuple[int, int]
) -> FloatArray:
    """Chessboard corners refined at full resolution, each in a window of its own.

    Each corner's half-window is a third of the distance to its nearest neighbour
    (the local square size, 2 to :data:`MAX_HALF_WINDOW` px). Its neighbourhood is
    cut out, smoothed by :data:`SMOOTHING_SIGMA` and handed to ``cv2.cornerSubPix``
    (:data:`calib.targets.base.SUBPIX_CRITERIA`); a corner whose window leaves the
    image keeps cornerSubPix's answer on the clipped crop.

    Args:
        gray: the full-resolution ``(H, W)`` image.
        corners: ``(columns * rows, 2)`` approximate corners (within a few pixels).
        pattern: ``(columns, rows)`` of the grid.

    Returns:
        ``(n, 2)`` float64 corners.
    """
    h, w = gray.shape
    halves = np.clip(grid_spacing(corners, pattern) / 3.0, 2, MAX_HALF_WINDOW).astype(int)
    pad = math.ceil(3 * SMOOTHING_SIGMA) + 4
    out = np.empty_like(corners)
    for k, ((u, v), half) in enumerate(zip(corners, halves, strict=True)):
        reach = int(half) + pad
        x0, y0 = max(0, round(u) - reach), max(0, round(v) - reach)
        x1, y1 = min(w, round(u) + reach + 1), min(h, round(v) + reach + 1)
        crop = cv2.GaussianBlur(gray[y0:y1, x0:x1], (0, 0), SMOOTHING_SIGMA)
        start = np.array([[[u - x0, v - y0]]], dtype=np.float32)
        found = cv2.cornerSubPix(crop, start, (int(half), int(half)), (-1, -1), SUBPIX_CRITERIA)
        out[k] = found.reshape(2) + np.array([x0, y0])
    return out


def board_crop(
    points: FloatArray, margin: float, shape: tuple[int, ...]
) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)``: the points' bounding box grown by ``margin`` px, inside the image."""
    h, w = shape[:2]
    x0, y0 = np.floor(points.min(axis=0) - margin).astype(int)
    x1, y1 = np.ceil(points.max(axis=0) + margin).astype(int) + 1
    return max(0, int(x0)), max(0, int(y0)), min(w, int(x1)), min(h, int(y1))
