"""ChArUco boards: corners of a partly visible ``cv2.aruco.CharucoBoard``.

Squares of side ``s``, markers of side ``m`` from a predefined dictionary
(``DICT_5X5_100``, ...). ``cv2.aruco.CharucoDetector`` finds the corners (markers
refined with ``CORNER_REFINE_SUBPIX``, then each chessboard corner interpolated from
its neighbouring markers and refined by ``cv2.cornerSubPix`` inside ``detectBoard``);
a view is kept when it has at least :data:`calib.targets.base.MIN_PARTIAL_POINTS`
corners that are not collinear. Ids and positions are OpenCV's
(``board.getChessboardCorners()``: the first inner corner is at ``(s, s, 0)``).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.errors import InvalidInputError
from calib.targets.base import MIN_PARTIAL_POINTS, Detection, Target, _positive
from calib.targets.images import gray_input

#: The ArUco dictionaries by OpenCV's predefined name (``cv2.aruco.DICT_*``).
DICTIONARIES: dict[str, int] = {
    name: int(getattr(cv2.aruco, name))
    for name in sorted(dir(cv2.aruco))
    if name.startswith("DICT_") and name.upper() == name
}


#: The dictionary a form offers first (the one OpenCV's ChArUco samples use).
DEFAULT_DICTIONARY = "DICT_5X5_100"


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

    def turns(self) -> tuple[int, ...]:
        """None: the markers say which way the board lies."""
        return ()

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
        gray = gray_input(image, name)
        size = (int(gray.shape[1]), int(gray.shape[0]))
        corners, ids, _, marker_ids = self.detector().detectBoard(gray)
        n = 0 if corners is None or ids is None else len(ids)
        if n < MIN_PARTIAL_POINTS:
            return self._rejected(name, size, self._why_not(n, marker_ids, gray))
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

    def _why_not(self, n: int, marker_ids: Any, gray: NDArray[Any]) -> str:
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
        if n == 0 and len(seen) >= 4:
            hint = self._corners_hint(seen, limit, gray)
        return (
            f"{n} ChArUco corners found ({len(seen)} markers), fewer than the "
            f"{MIN_PARTIAL_POINTS} a view needs{hint}"
        )

    def _corners_hint(self, seen: list[int], limit: int, gray: NDArray[Any]) -> str:
        """Why markers gave no corners, as a hint to append to the reason.

        The other layout (before / since OpenCV 4.6) when it finds corners in this image,
        else a board of another size than the pattern.
        """
        if self.pattern[1] % 2 == 0:  # the layouts differ for even row counts only
            other = cv2.aruco.CharucoBoard(
                self.pattern, self.square_size, self.marker_size, self._dict
            )
            other.setLegacyPattern(not self.legacy)
            corners, _, _, _ = cv2.aruco.CharucoDetector(other).detectBoard(gray)
            if corners is not None and len(corners) >= MIN_PARTIAL_POINTS:
                return (
                    "; the board was drawn by OpenCV since 4.6: leave out the legacy pattern"
                    if self.legacy
                    else "; a board drawn by OpenCV before 4.6 needs the legacy pattern"
                )
        return (
            f"; markers with ids 0..{max(seen)} seen where a {self.pattern_text} board has "
            f"ids 0..{limit - 1}: does the pattern (squares, COLSxROWS) match the board?"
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
