"""Pinhole camera intrinsics and the pixel <-> normalized conversions.

Conventions (docs/conventions.md): pixel coordinates have the centre of the
top-left pixel at (0, 0), as in OpenCV; normalized coordinates are
``(Xc/Zc, Yc/Zc)``; the camera matrix is

    A = [[alpha, gamma, u0], [0, beta, v0], [0, 0, 1]]

with ``gamma`` the skew (model.md section 1).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InvalidInputError, InvalidParameterError, ShapeError

FloatArray = NDArray[np.float64]


#: Largest image side (OpenCV takes sizes as int; no sensor comes near this).
MAX_IMAGE_SIDE = 100_000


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


def checked_size(size: object, name: str = "size") -> tuple[int, int]:
    """``size`` as ``(width, height)`` of positive integers.

    Raises:
        InvalidInputError: anything else, naming the value.
    """
    if (
        not isinstance(size, tuple | list)
        or len(size) != 2
        or not all(
            isinstance(v, int | np.integer) and not isinstance(v, bool) and v > 0 for v in size
        )
    ):
        raise InvalidInputError(
            f"{name} must be two positive integers (width, height), got {size!r}"
        )
    return int(size[0]), int(size[1])


def pixel_grid(size: tuple[int, int], columns: int, rows: int) -> FloatArray:
    """``(rows, columns, 2)`` pixels spanning an image from pixel centre ``(0, 0)`` to
    ``(width - 1, height - 1)``, evenly spaced (``columns``, ``rows`` >= 2).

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
    """Pixels ``(..., 2)`` of an image resized by ``(sx, sy)``: with the pixel-centre
    origin a resize maps ``u`` to ``(u + 0.5) sx - 0.5`` (likewise v)."""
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
            if not isinstance(value, int | float | np.floating | np.integer) or not math.isfinite(
                float(value)
            ):
                raise InvalidParameterError(
                    f"intrinsic {name} must be a finite number, got {value!r}"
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
