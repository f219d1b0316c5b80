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
  ``cv2.findChessboardCorners`` refined by ``cv2.cornerSubPix``. Corner (i, j)
  is at ``(i s, j s, 0)``, row by row, columns varying fastest.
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
limits follow the image size) and must be fully visible, as chessboards.
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.errors import InvalidInputError

IntArray = NDArray[np.int64]

#: Flags of the primary chessboard detector (sector based, sub-pixel accurate by itself).
SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
#: Flags of the fallback chessboard detector.
CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
#: cornerSubPix stopping rule: 0.001 px or 50 iterations.
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
#: Most points along one side of a board: a point needs a few pixels, so no
#: camera sees more; larger counts overflow OpenCV's int or allocate without bound.
MAX_PATTERN_SIDE = 1000
#: Fewest points a partial view (ChArUco) must keep to be used: a homography
#: needs 4, and a few more make its pose well determined.
MIN_PARTIAL_POINTS = 6
#: The ArUco dictionaries by OpenCV's predefined name (``cv2.aruco.DICT_*``).
DICTIONARIES: dict[str, int] = {
    name: int(getattr(cv2.aruco, name))
    for name in sorted(dir(cv2.aruco))
    if name.startswith("DICT_") and name.upper() == name
}
#: The dictionary a form offers first (the one OpenCV's ChArUco samples use).
DEFAULT_DICTIONARY = "DICT_5X5_100"
#: Circle blobs: the smallest area (px^2) a circle may have, and the largest as a
#: fraction of the image area.
MIN_CIRCLE_AREA = 12.0
MAX_CIRCLE_AREA_FRACTION = 0.05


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
        """JSON-ready dict; ``name=False`` leaves the name out (a detection is a
        property of the image's content, the name of one upload of it)."""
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


# -- patterns -------------------------------------------------------------------


def parse_pattern(text: str) -> tuple[int, int]:
    """Parse ``"9x6"`` (columns x rows) into ``(9, 6)``.

    Raises:
        InvalidInputError: not two integers >= 2 separated by ``x``.
    """
    match = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", str(text))
    if not match:
        raise InvalidInputError(f"pattern must look like 9x6 (columns x rows), got {text!r}")
    cols, rows = int(match.group(1)), int(match.group(2))
    _check_pattern((cols, rows))
    return cols, rows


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


# -- images -----------------------------------------------------------------------


def _as_gray(image: NDArray[Any], name: str) -> NDArray[np.uint8]:
    if image.size == 0:
        raise InvalidInputError(f"image {name!r} cannot be decoded (corrupt or not an image)")
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return np.ascontiguousarray(image)


def _gray_input(image: NDArray[Any], name: str) -> NDArray[np.uint8]:
    arr = np.asarray(image)
    if arr.ndim not in (2, 3):
        raise InvalidInputError(
            f"image {name!r} must be (H, W) or (H, W, 3), got shape {arr.shape}"
        )
    return _as_gray(arr, name)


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


def common_image_size(sizes: Sequence[tuple[str, tuple[int, int]]]) -> tuple[int, int]:
    """The one ``(width, height)`` of ``(name, (width, height))`` pairs (names may repeat).

    Raises:
        InvalidInputError: no images, or images of different sizes (each listed).
    """
    items = list(sizes)
    if not items:
        raise InvalidInputError("no images given")
    distinct = {tuple(s) for _, s in items}
    if len(distinct) != 1:
        listing = ", ".join(f"{n} {w}x{h}" for n, (w, h) in items)
        raise InvalidInputError(
            f"images have different sizes ({listing}); one calibration needs one size"
        )
    w, h = items[0][1]
    return int(w), int(h)


# -- targets ----------------------------------------------------------------------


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


class ChessboardTarget(Target):
    """A chessboard; ``pattern`` counts inner corners."""

    kind = "chessboard"
    counts = "inner corners"

    def object_points(self) -> FloatArray:
        return board_points(self.pattern, self.square_size)

    def detect(self, image: NDArray[Any], name: str = "") -> Detection:
        gray = _gray_input(image, name)
        size = (int(gray.shape[1]), int(gray.shape[0]))
        cols, rows = self.pattern
        found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=SB_FLAGS)
        if not found:
            found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=CLASSIC_FLAGS)
            if found:
                corners = cv2.cornerSubPix(
                    gray, corners, _subpix_window(corners, cols), (-1, -1), SUBPIX_CRITERIA
                )
        return self._grid(name, size, bool(found), corners)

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


class CharucoTarget(Target):
    """A ChArUco board: ``pattern`` counts squares, markers from an OpenCV dictionary.

    Args:
        pattern: ``(columns, rows)`` of squares, as ``cv2.aruco.CharucoBoard`` takes it.
        square_size: square side.
        marker_size: marker side, smaller than the square.
        dictionary: an OpenCV predefined dictionary name (a key of :data:`DICTIONARIES`).
        legacy: the layout OpenCV drew before 4.6.0 (``CharucoBoard.setLegacyPattern``);
            it differs from today's on boards with an even number of rows.

    Raises:
        InvalidInputError: an unknown dictionary, a marker not smaller than the
            square, or a board with more markers than the dictionary has.
    """

    kind = "charuco"
    partial = True
    counts = "squares"
    least = 3

    def __init__(
        self,
        pattern: tuple[int, int],
        square_size: float,
        marker_size: float | None = None,
        dictionary: str | None = None,
        legacy: bool = False,
    ) -> None:
        super().__init__(pattern, square_size)
        if marker_size is None:
            raise InvalidInputError("a charuco target needs the marker size (marker side)")
        self.marker_size = _positive(marker_size, "marker size")
        if self.marker_size >= self.square_size:
            raise InvalidInputError(
                f"marker size {self.marker_size:g} must be smaller than the square size "
                f"{self.square_size:g}"
            )
        if dictionary is None:
            raise InvalidInputError("a charuco target needs an ArUco dictionary, e.g. DICT_5X5_100")
        key = str(dictionary).strip().upper()
        if key not in DICTIONARIES:
            raise InvalidInputError(
                f"unknown ArUco dictionary {dictionary!r}; OpenCV's predefined ones are "
                f"{', '.join(DICTIONARIES)}"
            )
        self.dictionary = key
        self._dict = cv2.aruco.getPredefinedDictionary(DICTIONARIES[key])
        cols, rows = self.pattern
        if (cols - 1) * (rows - 1) < MIN_PARTIAL_POINTS:
            raise InvalidInputError(
                f"a {cols}x{rows} charuco board has {(cols - 1) * (rows - 1)} corners, fewer "
                f"than the {MIN_PARTIAL_POINTS} a view needs"
            )
        markers = (cols * rows) // 2
        available = int(self._dict.bytesList.shape[0])
        if markers > available:
            raise InvalidInputError(
                f"a {cols}x{rows} charuco board has {markers} markers but {key} has only "
                f"{available}"
            )
        self.board = cv2.aruco.CharucoBoard(
            (cols, rows), self.square_size, self.marker_size, self._dict
        )
        self.legacy = bool(legacy)
        self.board.setLegacyPattern(self.legacy)
        self._detector: Any = None

    @property
    def description(self) -> str:
        # Only the marker/square ratio changes what the detector sees.
        ratio = self.marker_size / self.square_size
        legacy = " legacy" if self.legacy else ""
        return f"charuco {self.pattern_text} {self.dictionary} m/s={ratio:.6g}{legacy}"

    def to_dict(self) -> dict[str, Any]:
        out = {**super().to_dict(), "marker_size": self.marker_size, "dictionary": self.dictionary}
        if self.legacy:
            out["legacy"] = True
        return out

    def object_points(self) -> FloatArray:
        return np.asarray(self.board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def detector(self) -> Any:
        """The ``cv2.aruco.CharucoDetector`` (made once; sub-pixel corners)."""
        if self._detector is None:
            params = cv2.aruco.DetectorParameters()
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            charuco = cv2.aruco.CharucoParameters()
            charuco.tryRefineMarkers = True
            self._detector = cv2.aruco.CharucoDetector(self.board, charuco, params)
        return self._detector

    def detect(self, image: NDArray[Any], name: str = "") -> Detection:
        gray = _gray_input(image, name)
        size = (int(gray.shape[1]), int(gray.shape[0]))
        corners, ids, _, marker_ids = self.detector().detectBoard(gray)
        n = 0 if corners is None or ids is None else len(ids)
        if n < MIN_PARTIAL_POINTS:
            return self._rejected(name, size, self._why_not(n, marker_ids))
        pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        id_arr = np.asarray(ids, dtype=np.int64).ravel()
        order = np.argsort(id_arr, kind="stable")
        pts, id_arr = pts[order], id_arr[order]
        if not np.isfinite(pts).all():
            return self._rejected(name, size, "non-finite ChArUco corners")
        if self.board.checkCharucoCornersCollinear(id_arr.astype(np.int32).reshape(-1, 1)):
            return self._rejected(
                name,
                size,
                f"the {n} ChArUco corners found lie on one line: the pose is undetermined",
            )
        return Detection(name, size, pts, None, id_arr)

    def _why_not(self, n: int, marker_ids: Any) -> str:
        seen = [] if marker_ids is None else np.asarray(marker_ids).ravel().tolist()
        limit = len(self.board.getIds())
        if not seen:
            return f"no {self.dictionary} markers of the charuco board found"
        beyond = [m for m in seen if m >= limit]
        if beyond:
            return (
                f"markers with ids up to {max(beyond)} seen but a {self.pattern_text} board has "
                f"ids 0..{limit - 1}: does the pattern match the board?"
            )
        hint = ""
        if n == 0 and len(seen) >= 4 and self.pattern[1] % 2 == 0:
            hint = (
                "; markers but no corners: a board drawn by OpenCV before 4.6 needs the "
                "legacy pattern" + (" (or does not need it)" if self.legacy else "")
            )
        return (
            f"{n} ChArUco corners found ({len(seen)} markers), fewer than the "
            f"{MIN_PARTIAL_POINTS} a view needs{hint}"
        )

    def draw(self, pixels_per_unit: float) -> tuple[NDArray[np.uint8], float]:
        cols, rows = self.pattern
        ppu = float(pixels_per_unit)
        margin = self.square_size
        m = round(ppu * margin)
        w = round(ppu * cols * self.square_size) + 2 * m
        h = round(ppu * rows * self.square_size) + 2 * m
        image = self.board.generateImage((w, h), marginSize=m, borderBits=1)
        return np.asarray(image, dtype=np.uint8), margin


def blob_detector(image_size: tuple[int, int]) -> Any:
    """The ``cv2.SimpleBlobDetector`` of circle grids in images of ``(width, height)``:
    blobs of :data:`MIN_CIRCLE_AREA` px^2 up to :data:`MAX_CIRCLE_AREA_FRACTION` of the
    image (OpenCV's default limit, 5000 px^2, misses the circles of a near grid)."""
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
        gray = _gray_input(image, name)
        h, w = gray.shape
        found, centres = cv2.findCirclesGrid(
            gray, self.pattern, flags=self.flags, blobDetector=blob_detector((w, h))
        )
        return self._grid(name, (int(w), int(h)), bool(found), centres)

    def _centres_ij(self) -> tuple[IntArray, IntArray]:
        cols, rows = self.pattern
        i, j = np.mgrid[0:rows, 0:cols]
        return i.ravel(), j.ravel()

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

    def object_points(self) -> FloatArray:
        i, j = self._centres_ij()
        s = self.square_size
        return np.stack([j * s, i * s, np.zeros(len(i))], axis=1).astype(np.float64)


class AsymmetricCirclesTarget(CircleGridTarget):
    """OpenCV's asymmetric circle grid: centre (i, j) at ``((2 j + i mod 2) s, i s, 0)``."""

    kind = "acircles"
    flags = cv2.CALIB_CB_ASYMMETRIC_GRID
    radius = 0.35

    def object_points(self) -> FloatArray:
        i, j = self._centres_ij()
        s = self.square_size
        return np.stack([(2 * j + i % 2) * s, i * s, np.zeros(len(i))], axis=1).astype(np.float64)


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
        marker_size, dictionary: ChArUco only (and required there).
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
    """Inverse of :meth:`Target.to_dict`; a record without ``target`` is a chessboard
    (what calibrations stored before there were other targets).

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


def _subpix_window(corners: NDArray[Any], cols: int) -> tuple[int, int]:
    """Half-window of cornerSubPix: a third of the smallest corner spacing, 2..11 px."""
    pts = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    spacing = np.hypot(*np.diff(pts, axis=0).T)
    step = float(np.min(spacing[np.arange(len(spacing)) % cols != cols - 1], initial=33.0))
    half = int(np.clip(step / 3.0, 2, 11))
    return half, half
