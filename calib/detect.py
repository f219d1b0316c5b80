"""Chessboard corner detection and the images it works on.

``detect_corners`` finds the inner corners of a chessboard with OpenCV's
sector-based detector (``cv2.findChessboardCornersSB`` with EXHAUSTIVE |
ACCURACY), falling back to the classic ``cv2.findChessboardCorners`` refined
by ``cv2.cornerSubPix``. Every image gets a :class:`Detection`: the corners, or
the reason it was rejected, so a caller can report and skip it.

A pattern is ``(columns, rows)`` of *inner* corners, as OpenCV counts them;
corners come back row by row, columns varying fastest, matching
:func:`board_points`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.errors import InvalidInputError

#: Flags of the primary detector (sector based, sub-pixel accurate by itself).
SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
#: Flags of the fallback detector.
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
#: cornerSubPix stopping rule for the fallback: 0.001 px or 50 iterations.
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
#: Most inner corners along one side of a board: a corner needs a few pixels, so no
#: camera sees more; larger counts overflow OpenCV's int or allocate without bound.
MAX_PATTERN_SIDE = 1000


@dataclass(frozen=True)
class Detection:
    """The outcome of corner detection on one image.

    Attributes:
        name: the image's name (file name or upload name).
        image_size: ``(width, height)`` in pixels.
        corners: ``(N, 2)`` float64 pixel coordinates, or None when rejected.
        reason: why the image was rejected, None when corners were found.
    """

    name: str
    image_size: tuple[int, int]
    corners: FloatArray | None
    reason: str | None = None

    @property
    def ok(self) -> bool:
        return self.corners is not None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "image_size": list(self.image_size),
            "corners": None if self.corners is None else self.corners.tolist(),
            "reason": self.reason,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Detection:
        try:
            corners = data["corners"]
            size = data["image_size"]
            return cls(
                str(data["name"]),
                (int(size[0]), int(size[1])),
                None if corners is None else np.asarray(corners, dtype=np.float64).reshape(-1, 2),
                data.get("reason"),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InvalidInputError(f"malformed detection record: {exc}") from exc


def parse_pattern(text: str) -> tuple[int, int]:
    """Parse ``"9x6"`` (columns x rows of inner corners) into ``(9, 6)``.

    Raises:
        InvalidInputError: not two integers >= 2 separated by ``x``.
    """
    match = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", str(text))
    if not match:
        raise InvalidInputError(f"pattern must look like 9x6 (inner corners), got {text!r}")
    cols, rows = int(match.group(1)), int(match.group(2))
    _check_pattern((cols, rows))
    return cols, rows


def _check_pattern(pattern: tuple[int, int]) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in pattern)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"pattern must be (columns, rows), got {pattern!r}") from exc
    if cols < 2 or rows < 2:
        raise InvalidInputError(f"pattern needs at least 2x2 inner corners, got {cols}x{rows}")
    if cols > MAX_PATTERN_SIDE or rows > MAX_PATTERN_SIDE:
        raise InvalidInputError(
            f"pattern {cols}x{rows} has more than {MAX_PATTERN_SIDE} inner corners along a side"
        )
    return cols, rows


def board_points(pattern: tuple[int, int], square_size: float) -> FloatArray:
    """Object points of a chessboard's inner corners, in square-size units.

    Args:
        pattern: ``(columns, rows)`` of inner corners.
        square_size: side of one square in user units (e.g. mm), > 0.

    Returns:
        ``(columns * rows, 3)`` points ``(i s, j s, 0)``, row by row, columns
        varying fastest (OpenCV's corner order).

    Raises:
        InvalidInputError: bad pattern or square size.

    Example:
        >>> board_points((3, 2), 10.0)[:4].tolist()
        [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0], [0.0, 10.0, 0.0]]
    """
    cols, rows = _check_pattern(pattern)
    s = float(square_size)
    if not (np.isfinite(s) and s > 0):
        raise InvalidInputError(f"square size must be a positive number, got {square_size!r}")
    j, i = np.mgrid[0:rows, 0:cols]
    pts = np.zeros((rows * cols, 3))
    pts[:, 0] = i.ravel() * s
    pts[:, 1] = j.ravel() * s
    return pts


def _as_gray(image: NDArray[Any], name: str) -> NDArray[np.uint8]:
    if image.size == 0:
        raise InvalidInputError(f"image {name!r} cannot be decoded (corrupt or not an image)")
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return np.ascontiguousarray(image)


def load_image(path: str | Path) -> NDArray[np.uint8]:
    """Read an image file as grayscale uint8 ``(H, W)``.

    Raises:
        InvalidInputError: naming the file when it is missing, unreadable or corrupt.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InvalidInputError(f"cannot read image {str(p)!r}: {exc.strerror}") from exc
    return decode_image(data, str(p))


def decode_image(data: bytes, name: str) -> NDArray[np.uint8]:
    """Decode encoded image bytes (PNG, JPEG, ...) as grayscale uint8 ``(H, W)``.

    Raises:
        InvalidInputError: naming ``name`` when the bytes are not a decodable image.
    """
    if not data:
        raise InvalidInputError(f"image {name!r} is empty")
    buf = np.frombuffer(data, dtype=np.uint8)
    try:
        image = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    except cv2.error as exc:
        raise InvalidInputError(f"image {name!r} cannot be decoded: {exc}") from exc
    if image is None:
        raise InvalidInputError(f"image {name!r} cannot be decoded (corrupt or not an image)")
    return _as_gray(image, name)


def detect_corners(image: NDArray[Any], pattern: tuple[int, int], name: str = "") -> Detection:
    """Find the inner corners of a chessboard.

    Args:
        image: ``(H, W)`` grayscale (or ``(H, W, 3)`` BGR) image.
        pattern: ``(columns, rows)`` of inner corners.
        name: image name carried into the result.

    Returns:
        A :class:`Detection`: ``(columns * rows, 2)`` corners in pixels
        (pixel-centre origin), or ``corners=None`` and the reason.

    Raises:
        InvalidInputError: bad pattern, or an image that is not a 2-D array.
    """
    cols, rows = _check_pattern(pattern)
    arr = np.asarray(image)
    if arr.ndim not in (2, 3):
        raise InvalidInputError(
            f"image {name!r} must be (H, W) or (H, W, 3), got shape {arr.shape}"
        )
    gray = _as_gray(arr, name)
    h, w = gray.shape
    size = (int(w), int(h))
    found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=SB_FLAGS)
    if not found:
        found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=CLASSIC_FLAGS)
        if found:
            corners = cv2.cornerSubPix(
                gray, corners, _subpix_window(corners, cols), (-1, -1), SUBPIX_CRITERIA
            )
    if not found or corners is None:
        return Detection(name, size, None, f"chessboard with {cols}x{rows} inner corners not found")
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    if len(pts) != cols * rows or not np.isfinite(pts).all():
        return Detection(
            name, size, None, f"incomplete {cols}x{rows} chessboard ({len(pts)} corners)"
        )
    return Detection(name, size, pts)


def _subpix_window(corners: NDArray[Any], cols: int) -> tuple[int, int]:
    """Half-window of cornerSubPix: a third of the smallest corner spacing, 2..11 px."""
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    spacing = np.hypot(*np.diff(pts, axis=0).T)
    step = float(np.min(spacing[np.arange(len(spacing)) % cols != cols - 1], initial=33.0))
    half = int(np.clip(step / 3.0, 2, 11))
    return half, half
