"""Calibration targets: what a target looks like, and finding it in an image.

One interface for every planar target: a :class:`Target` describes the board
(its kind, ``pattern``, sizes), knows the object points of all its feature
points (``(N, 3)``, Z = 0, indexed by point id) and detects them in an image,
returning a :class:`Detection` -- the pixels and the ids of the points found, or
the reason the image was rejected, so a caller can report and skip it. The
registry :data:`TARGETS` maps a kind to its class; :func:`make_target` builds one.

Kinds (``pattern`` is always ``(columns, rows)`` as OpenCV takes it):

- ``chessboard``: inner corners; OpenCV's sector detector
  (``cv2.findChessboardCornersSB`` with EXHAUSTIVE | ACCURACY), falling back to
  ``cv2.findChessboardCorners`` refined by ``cv2.cornerSubPix``; on large images
  found on a reduced copy and refined at full size corner by corner
  (:mod:`calib.targets.coarse`). Corner (i, j) is at ``(i s, j s, 0)``, row by
  row, columns varying fastest.
- ``charuco``: squares of a ``cv2.aruco.CharucoBoard`` with square side ``s``,
  marker side ``m`` and a predefined dictionary (``DICT_5X5_100``, ...);
  ``cv2.aruco.CharucoDetector`` finds the corners of a partly visible board
  (markers refined with ``CORNER_REFINE_SUBPIX``, then each chessboard corner
  interpolated from its neighbouring markers and refined by ``cv2.cornerSubPix``
  inside ``detectBoard``; a further cornerSubPix pass measured no better), and a
  view is kept when it has at least :data:`MIN_PARTIAL_POINTS` corners that are
  not collinear. Corner ids and positions are OpenCV's
  (``board.getChessboardCorners()``: the first inner corner is at ``(s, s, 0)``).
- ``circles``: a symmetric grid of circles, centre (i, j) at ``(i s, j s, 0)``.
- ``acircles``: OpenCV's asymmetric grid, centre (j, i) at
  ``((2 j + i mod 2) s, i s, 0)`` (``s`` is OpenCV's spacing).

Circle grids are found with ``cv2.findCirclesGrid`` (a blob detector whose area
limits follow the image size; on large images first on a reduced copy, then at full
size around the grid) and must be fully visible, as chessboards.

:func:`detect_images` detects many images on every core, decoding lazy sources
(:data:`calib.targets.views.ImageSource`) only when their turn comes.
"""

from __future__ import annotations

from typing import Any

from calib.errors import InvalidInputError
from calib.targets.base import (
    MIN_PARTIAL_POINTS,
    Detection,
    Target,
    board_points,
    parse_pattern,
)
from calib.targets.charuco import DEFAULT_DICTIONARY, DICTIONARIES, CharucoTarget
from calib.targets.chessboard import ChessboardTarget
from calib.targets.circles import AsymmetricCirclesTarget, CirclesTarget
from calib.targets.images import common_image_size, decode_image, load_image
from calib.targets.views import View, detect_images, views_from_detections

#: The target kinds by name.
TARGETS: dict[str, type[Target]] = {
    cls.kind: cls
    for cls in (ChessboardTarget, CharucoTarget, CirclesTarget, AsymmetricCirclesTarget)
}


DEFAULT_TARGET = ChessboardTarget.kind


def make_target(
    kind: str = DEFAULT_TARGET,
    pattern: tuple[int, int] | str = (9, 6),
    square_size: float = 1.0,
    marker_size: float | None = None,
    dictionary: str | None = None,
    legacy: bool = False,
) -> Target:
    """A target from its description (as the CLI and the HTTP API take it).

    Args:
        kind: a key of :data:`TARGETS`.
        pattern: ``(columns, rows)`` or ``"COLSxROWS"``.
        square_size: square side or grid spacing, > 0.
        marker_size: ChArUco only (and required there): the marker side, smaller
            than the square.
        dictionary: ChArUco only (and required there): an OpenCV predefined
            dictionary name.
        legacy: ChArUco only: OpenCV's layout before 4.6 (:class:`CharucoTarget`).

    Raises:
        InvalidInputError: an unknown kind, a bad pattern or size, ChArUco
            options given to another kind, or invalid ChArUco options.

    Example:
        >>> make_target("acircles", "4x11", 2.0).object_points()[:3, :2].tolist()
        [[0.0, 0.0], [4.0, 0.0], [8.0, 0.0]]
    """
    cls = TARGETS.get(str(kind))
    if cls is None:
        raise InvalidInputError(f"unknown target {kind!r}; known: {', '.join(TARGETS)}")
    pat = parse_pattern(pattern) if isinstance(pattern, str) else pattern
    if cls is CharucoTarget:
        return CharucoTarget(pat, square_size, marker_size, dictionary, legacy)
    extra = [
        n
        for n, v in (("marker size", marker_size), ("dictionary", dictionary), ("legacy", legacy))
        if v
    ]
    if extra:
        raise InvalidInputError(f"{' and '.join(extra)} only apply to a charuco target, not {kind}")
    return cls(pat, square_size)


def target_from_dict(data: dict[str, Any]) -> Target:
    """Inverse of :meth:`Target.to_dict`.

    A record without ``target`` is a chessboard (what calibrations stored before
    there were other targets).

    Raises:
        InvalidInputError: as :func:`make_target`, or fields missing.
    """
    try:
        return make_target(
            str(data.get("target") or DEFAULT_TARGET),
            str(data["pattern"]),
            float(data["square_size"]),
            data.get("marker_size"),
            data.get("dictionary"),
            bool(data.get("legacy", False)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, InvalidInputError):
            raise
        raise InvalidInputError(f"malformed target description: {exc!r}") from exc


__all__ = [
    "DEFAULT_DICTIONARY",
    "DEFAULT_TARGET",
    "DICTIONARIES",
    "MIN_PARTIAL_POINTS",
    "TARGETS",
    "AsymmetricCirclesTarget",
    "CharucoTarget",
    "ChessboardTarget",
    "CirclesTarget",
    "Detection",
    "Target",
    "View",
    "board_points",
    "common_image_size",
    "decode_image",
    "detect_images",
    "load_image",
    "make_target",
    "parse_pattern",
    "target_from_dict",
    "views_from_detections",
]
