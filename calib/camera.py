"""Pinhole camera intrinsics and the pixel <-> normalized conversions.

Conventions (docs/conventions.md): pixel coordinates have the centre of the
top-left pixel at (0, 0), as in OpenCV; normalized coordinates are
``(Xc/Zc, Yc/Zc)``; the camera matrix is

    A = [[alpha, gamma, u0], [0, beta, v0], [0, 0, 1]]

with ``gamma`` the skew (model.md section 1).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InvalidInputError, InvalidParameterError, ShapeError
from calib.jsonread import shown

FloatArray = NDArray[np.float64]


#: Largest image side (OpenCV takes sizes as int; no sensor comes near this).
MAX_IMAGE_SIDE = 100_000


#: What no camera does, refused outright wherever a camera comes from (a calibration's
#: start, an imported profile): fy / fx beyond this factor of 1, or a focal length
#: outside this many image diagonals (from a field of view near 180 deg to one of
#: ~0.06 deg). The quality gate (calib.calibration.gate) judges plausible cameras
#: finely, with thresholds of its own policy.
MAX_ASPECT = 5.0
FOCAL_DIAGONALS = (0.01, 1000.0)


def implausible_camera(fx: float, fy: float, image_size: tuple[int, int]) -> str | None:
    """Why focal lengths ``fx``, ``fy`` (px) are no camera's for this image size, or None."""
    w, h = image_size
    lo, hi = (f * math.hypot(w, h) for f in FOCAL_DIAGONALS)
    for name, f in (("fx", fx), ("fy", fy)):
        if not (math.isfinite(f) and lo <= f <= hi):
            return (
                f"{name} = {f:.4g} px for a {w}x{h} image, outside {lo:.4g} to {hi:.4g} "
                f"({FOCAL_DIAGONALS[0]:g} to {FOCAL_DIAGONALS[1]:g} image diagonals)"
            )
    if not 1.0 / MAX_ASPECT < fy / fx < MAX_ASPECT:
        return f"fy / fx = {fy / fx:.4g} (fx = {fx:.4g}, fy = {fy:.4g} px), beyond a factor of {MAX_ASPECT:g}"
    return None


def as_points(points: ArrayLike, name: str = "points", dim: int = 2) -> FloatArray:
    """Return ``points`` as a float64 array of shape ``(..., dim)``.

    Raises:
        ShapeError: if the last axis is not ``dim`` long or values are not numeric.
    """
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be numeric, got {type(points).__name__}") from exc
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise ShapeError(f"{name} must have shape (..., {dim}), got {arr.shape}")
    return arr


def checked_size(size: object, name: str = "size", most: int = MAX_IMAGE_SIDE) -> tuple[int, int]:
    """``size`` as ``(width, height)`` of integers in ``[1, most]``: the one size rule.

    Args:
        size: a ``(width, height)`` pair.
        name: what the size is, for the message.
        most: the largest side allowed (:data:`MAX_IMAGE_SIDE`; maps take
            :data:`calib.maps.tables.MAX_SIDE`, what ``cv2.remap`` takes).

    Raises:
        InvalidInputError: anything else, naming the value.
    """
    if not isinstance(size, tuple | list) or len(size) != 2:
        raise InvalidInputError(f"{name} must be (width, height), got {shown(size)}")
    for side, v in zip(("width", "height"), size, strict=True):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or not 1 <= int(v) <= most:
            raise InvalidInputError(
                f"{name} {side} must be an integer in [1, {most}], got {shown(v)}"
            )
    return int(size[0]), int(size[1])


#: The ``AxB`` grammar of sizes, grids and patterns (``1920x1080``, ``9x6``, ``9×6``).
_PAIR = re.compile(r"\s*(\d{1,18})\s*[xX×]\s*(\d{1,18})\s*", re.ASCII)


def parse_pair(text: object, what: str = "size", example: str = "1920x1080") -> tuple[int, int]:
    """``"AxB"`` as ``(A, B)``: the one grammar of sizes, grids and patterns as text.

    Only the form is checked here; each caller bounds the numbers itself
    (:func:`checked_size`, :func:`calib.targets.base.parse_pattern`).

    Raises:
        InvalidInputError: not two whole numbers joined by ``x``, naming the text.

    Example:
        >>> parse_pair("1920x1080")
        (1920, 1080)
    """
    match = _PAIR.fullmatch(text) if isinstance(text, str) else None
    if not match:
        raise InvalidInputError(f"{what} must look like {example}, got {shown(text)}")
    return int(match.group(1)), int(match.group(2))


def pixel_grid(size: tuple[int, int], columns: int, rows: int) -> FloatArray:
    """``(rows, columns, 2)`` pixels spanning an image, evenly spaced.

    From pixel centre ``(0, 0)`` to ``(width - 1, height - 1)`` (``columns``,
    ``rows`` >= 2).

    Raises:
        InvalidInputError: a bad size.
        InvalidParameterError: a count that is not an integer >= 2.
    """
    w, h = checked_size(size)
    for name, value in (("columns", columns), ("rows", rows)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 2:
            raise InvalidParameterError(f"grid {name} must be an integer >= 2, got {value!r}")
    u = np.linspace(0.0, w - 1.0, int(columns))
    v = np.linspace(0.0, h - 1.0, int(rows))
    U, V = np.meshgrid(u, v)
    return np.stack([U, V], axis=-1)


def resized_pixels(pixels: ArrayLike, scale: tuple[float, float]) -> FloatArray:
    """Pixels ``(..., 2)`` of an image resized by ``(sx, sy)``.

    With the pixel-centre origin a resize maps ``u`` to ``(u + 0.5) sx - 0.5``
    (likewise v).
    """
    p = as_points(pixels)
    out = np.empty_like(p)
    out[..., 0] = (p[..., 0] + 0.5) * scale[0] - 0.5
    out[..., 1] = (p[..., 1] + 0.5) * scale[1] - 0.5
    return out


@dataclass(frozen=True)
class Intrinsics:
    """The five intrinsic parameters (alpha, gamma, beta, u0, v0) of model.md eq. (1).

    Example:
        >>> K = Intrinsics(1000.0, 0.0, 1000.0, 959.5, 539.5)
        >>> K.pixels_from_normalized([[0.1, -0.2]]).tolist()
        [[1059.5, 339.5]]
    """

    alpha: float
    gamma: float
    beta: float
    u0: float
    v0: float

    def __post_init__(self) -> None:
        for name in ("alpha", "gamma", "beta", "u0", "v0"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float | np.floating | np.integer)
                or not math.isfinite(value)  # an int too large for a float: OverflowError
            ):
                raise InvalidParameterError(
                    f"intrinsic {name} must be a finite number, got {shown(value)}"
                )
            object.__setattr__(self, name, float(value))
        if self.alpha <= 0 or self.beta <= 0:
            raise InvalidParameterError(
                f"focal lengths must be positive, got alpha={self.alpha}, beta={self.beta}"
            )

    @property
    def K(self) -> FloatArray:
        """The 3x3 camera matrix A."""
        return np.array(
            [[self.alpha, self.gamma, self.u0], [0.0, self.beta, self.v0], [0.0, 0.0, 1.0]]
        )

    @classmethod
    def from_matrix(cls, K: ArrayLike) -> Intrinsics:
        """Build from a 3x3 camera matrix (OpenCV's ``cameraMatrix``)."""
        arr = np.asarray(K, dtype=np.float64)
        if arr.shape != (3, 3):
            raise ShapeError(f"camera matrix must be 3x3, got {arr.shape}")
        if not np.allclose(arr[2], [0.0, 0.0, 1.0]) or arr[1, 0] != 0.0:
            raise InvalidParameterError(
                f"camera matrix must be upper triangular with K[2] = [0, 0, 1], got {arr.tolist()}"
            )
        return cls(arr[0, 0], arr[0, 1], arr[1, 1], arr[0, 2], arr[1, 2])

    def pixels_from_normalized(self, xy: ArrayLike) -> FloatArray:
        """Map normalized (distorted) coordinates ``(..., 2)`` to pixels ``(..., 2)``."""
        p = as_points(xy, "normalized points")
        out = np.empty_like(p)
        out[..., 0] = self.alpha * p[..., 0] + self.gamma * p[..., 1] + self.u0
        out[..., 1] = self.beta * p[..., 1] + self.v0
        return out

    def normalized_from_pixels(self, uv: ArrayLike) -> FloatArray:
        """Map pixels ``(..., 2)`` to normalized coordinates ``(..., 2)`` (inverse of A, skew included)."""
        p = as_points(uv, "pixels")
        out = np.empty_like(p)
        out[..., 1] = (p[..., 1] - self.v0) / self.beta
        out[..., 0] = (p[..., 0] - self.u0 - self.gamma * out[..., 1]) / self.alpha
        return out

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Intrinsics:
        try:
            return cls(*(data[k] for k in ("alpha", "gamma", "beta", "u0", "v0")))
        except KeyError as exc:
            raise InvalidParameterError(f"intrinsics missing {exc.args[0]!r}") from exc
