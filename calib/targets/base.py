"""What every calibration target is: :class:`Target` (geometry and detector) and :class:`Detection`.

A target is planar (Z = 0); its object points are indexed by point id and a
detection gives the pixels and ids of the points found, or the reason the image was
rejected. ``pattern`` is always ``(columns, rows)`` as OpenCV takes it. The kinds
live in their own modules and are registered in :data:`calib.targets.TARGETS`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, parse_pair
from calib.errors import InvalidInputError

IntArray = NDArray[np.int64]


#: cornerSubPix stopping rule: 0.001 px or 50 iterations.
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)


#: Most points along one side of a board: a point needs a few pixels, so no
#: camera sees more; larger counts overflow OpenCV's int or allocate without bound.
MAX_PATTERN_SIDE = 1000


#: Fewest points a partial view (ChArUco) must keep to be used: a homography
#: needs 4, and a few more make its pose well determined.
MIN_PARTIAL_POINTS = 6


@dataclass(frozen=True)
class Detection:
    """The outcome of target detection on one image.

    Attributes:
        name: the image's name (file name or upload name).
        image_size: ``(width, height)`` in pixels.
        corners: ``(n, 2)`` float64 pixels of the points found (corners or circle
            centres, pixel-centre origin), or None when rejected.
        reason: why the image was rejected, None when points were found.
        ids: ``(n,)`` ids of the points found (indices into the target's
            :meth:`Target.object_points`); None when rejected.
    """

    name: str
    image_size: tuple[int, int]
    corners: FloatArray | None
    reason: str | None = None
    ids: IntArray | None = None

    def __post_init__(self) -> None:
        if self.corners is not None and self.ids is None:
            object.__setattr__(self, "ids", np.arange(len(self.corners), dtype=np.int64))

    @property
    def ok(self) -> bool:
        return self.corners is not None

    def to_dict(self, name: bool = True) -> dict[str, Any]:
        """JSON-ready dict.

        ``name=False`` leaves the name out (a detection is a property of the
        image's content, the name of one upload of it).
        """
        out: dict[str, Any] = {
            "image_size": list(self.image_size),
            "corners": None if self.corners is None else self.corners.tolist(),
            "ids": None if self.ids is None else self.ids.tolist(),
            "reason": self.reason,
        }
        if name:
            out["name"] = self.name
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], name: str | None = None) -> Detection:
        """Inverse of :meth:`to_dict`; ``name`` (the upload's) wins over a stored one.

        Raises:
            InvalidInputError: a malformed record.
        """
        try:
            corners = data["corners"]
            size = data["image_size"]
            pts = None if corners is None else np.asarray(corners, np.float64).reshape(-1, 2)
            ids = data.get("ids")
            id_arr = None if ids is None or pts is None else np.asarray(ids, np.int64).ravel()
            if id_arr is not None and pts is not None and len(id_arr) != len(pts):
                raise ValueError(f"{len(id_arr)} ids for {len(pts)} points")
            return cls(
                str(name if name is not None else data.get("name", "")),
                (int(size[0]), int(size[1])),
                pts,
                data.get("reason"),
                id_arr,
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InvalidInputError(f"malformed detection record: {exc}") from exc


def parse_pattern(text: str) -> tuple[int, int]:
    """Parse ``"9x6"`` (columns x rows) into ``(9, 6)``.

    Raises:
        InvalidInputError: not two integers >= 2 separated by ``x``.
    """
    pattern = parse_pair(text, "pattern", "9x6 (columns x rows)")
    _check_pattern(pattern)
    return pattern


def _check_pattern(
    pattern: tuple[int, int], least: int = 2, what: str = "points"
) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in pattern)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"pattern must be (columns, rows), got {pattern!r}") from exc
    if cols < least or rows < least:
        raise InvalidInputError(f"pattern needs at least {least}x{least} {what}, got {cols}x{rows}")
    if cols > MAX_PATTERN_SIDE or rows > MAX_PATTERN_SIDE:
        raise InvalidInputError(
            f"pattern {cols}x{rows} has more than {MAX_PATTERN_SIDE} {what} along a side"
        )
    return cols, rows


def _positive(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise InvalidInputError(f"{what} must be a positive number, got {value!r}")
    return v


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
    cols, rows = _check_pattern(pattern, what="inner corners")
    s = _positive(square_size, "square size")
    j, i = np.mgrid[0:rows, 0:cols]
    pts = np.zeros((rows * cols, 3))
    pts[:, 0] = i.ravel() * s
    pts[:, 1] = j.ravel() * s
    return pts


class Target(ABC):
    """A planar calibration target: its geometry and its detector.

    Subclasses set :attr:`kind` and implement :meth:`object_points`,
    :meth:`detect` and :meth:`draw`; each is registered in :data:`TARGETS`.

    Attributes:
        pattern: ``(columns, rows)`` as OpenCV takes it for this kind.
        square_size: square side (chessboard, ChArUco) or grid spacing (circles), > 0.
    """

    kind: ClassVar[str]
    #: Whether a view that sees part of the target is kept.
    partial: ClassVar[bool] = False
    #: What the two numbers of ``pattern`` count (for messages).
    counts: ClassVar[str] = "points"
    #: Smallest columns/rows a pattern of this kind may have.
    least: ClassVar[int] = 2

    def __init__(self, pattern: tuple[int, int], square_size: float) -> None:
        self.pattern = _check_pattern(pattern, self.least, self.counts)
        self.square_size = _positive(square_size, "square size")

    @property
    def pattern_text(self) -> str:
        return f"{self.pattern[0]}x{self.pattern[1]}"

    @property
    def description(self) -> str:
        """Everything that decides what the detector finds, as one string (a cache key)."""
        return f"{self.kind} {self.pattern_text}"

    def to_dict(self) -> dict[str, Any]:
        return {"target": self.kind, "pattern": self.pattern_text, "square_size": self.square_size}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.to_dict()})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Target) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(tuple(sorted(self.to_dict().items())))

    @abstractmethod
    def object_points(self) -> FloatArray:
        """``(N, 3)`` target points, Z = 0, in ``square_size`` units; row k has id k."""

    @abstractmethod
    def detect(self, image: NDArray[Any], name: str = "") -> Detection:
        """Find the target in ``(H, W)`` grayscale (or BGR) ``image``.

        Returns:
            A :class:`Detection` with pixels and ids, or ``corners=None`` and the reason.

        Raises:
            InvalidInputError: an array that is not an image.
        """

    @abstractmethod
    def draw(self, pixels_per_unit: float) -> tuple[NDArray[np.uint8], float]:
        """The printable target: a grayscale image and its margin in target units.

        Pixel ``(u, v)`` of the image (pixel-centre origin) shows the target point
        ``((u + 0.5) / pixels_per_unit - margin, (v + 0.5) / pixels_per_unit - margin)``.
        """

    def turns(self) -> tuple[int, ...]:
        """In-plane turns (degrees: 90, 180, 270) that map the target onto itself.

        A detector cannot tell the target from its turned copy, so the order of the
        points it finds (and the frame they give) is ambiguous by these turns. Here: the
        turns that map the object points onto themselves (identical circles); targets
        that look different (square colours, markers) say less.
        """
        pts = self.object_points()[:, :2]
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
        unit = self.square_size * 1e-6

        def key(p: FloatArray) -> set[tuple[int, int]]:
            return {(round(x), round(y)) for x, y in ((p - centre) / unit).tolist()}

        same = key(pts)
        d = pts - centre
        turned = {90: np.stack([-d[:, 1], d[:, 0]], axis=1), 180: -d}
        turned[270] = -turned[90]
        return tuple(t for t, p in turned.items() if key(p + centre) == same)

    def object_points_of(self, detection: Detection) -> FloatArray:
        """``(n, 3)`` object points of the points a detection found (by their ids)."""
        if detection.ids is None:
            raise InvalidInputError(f"detection {detection.name!r} found no points")
        obj = self.object_points()
        ids = detection.ids
        if len(ids) and (ids.min() < 0 or ids.max() >= len(obj)):
            raise InvalidInputError(
                f"detection {detection.name!r} has point ids outside 0..{len(obj) - 1} of "
                f"the {self.description} target"
            )
        return obj[ids]

    def _rejected(self, name: str, size: tuple[int, int], reason: str) -> Detection:
        return Detection(name, size, None, reason)

    def _grid(self, name: str, size: tuple[int, int], found: bool, pts: Any) -> Detection:
        """A full-grid detection: all ``columns x rows`` points, or rejected."""
        cols, rows = self.pattern
        if not found or pts is None:
            return self._rejected(
                name, size, f"{self.kind} with {cols}x{rows} {self.counts} not found"
            )
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if len(pts) != cols * rows or not np.isfinite(pts).all():
            return self._rejected(
                name, size, f"incomplete {cols}x{rows} {self.kind} ({len(pts)} points)"
            )
        return Detection(name, size, pts)


def _subpix_window(corners: NDArray[Any], cols: int) -> tuple[int, int]:
    """Half-window of cornerSubPix: a third of the smallest corner spacing, 2..11 px."""
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    spacing = np.hypot(*np.diff(pts, axis=0).T)
    step = float(np.min(spacing[np.arange(len(spacing)) % cols != cols - 1], initial=33.0))
    half = int(np.clip(step / 3.0, 2, 11))
    return half, half
