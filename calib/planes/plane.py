"""The measurement plane of one camera and the points measured on it: the result types.

A :class:`Plane` is the pose of a plane in the camera frame, ``X_cam = R X_plane + t``
(Rodrigues ``rvec``, ``tvec`` in mm), estimated from one view of a target lying on it
(:func:`calib.planes.estimate.estimate_plane`). Its frame is the target's own: origin
at the target's object point (0, 0), x and y along the target's object axes, z along
the target's normal; ``tvec`` is already moved by ``thickness`` along that normal, away
from the camera (the conveyor under a board). The view itself (its object points and
pixels) is kept, so the plane can be estimated again with another profile version.

:class:`PlanePoints` is what :func:`calib.planes.measure.pixels_to_plane` and
:func:`calib.planes.measure.plane_to_pixels` return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, checked_size
from calib.errors import InvalidInputError
from calib.jsonread import load_json, shown
from calib.points import rotation_matrix

#: The ``format`` of a plane document (:meth:`Plane.to_dict`) and its version.
PLANE_FORMAT = "undistort-plane"
PLANE_FORMAT_VERSION = 1

#: Most points a plane's view may hold (a dense ChArUco board has a few thousand).
MAX_PLANE_POINTS = 100_000

#: Largest coordinate (mm or px) and thickness a plane document may hold.
MAX_COORDINATE = 1e9
MAX_THICKNESS_MM = 1e6

#: Longest ambiguity note.
MAX_NOTE_CHARS = 1000

#: Relative tolerance of the covariance's symmetry and positive semi-definiteness.
_COV_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Plane:
    """The measurement plane of one camera, JSON-ready (:meth:`to_dict`).

    Attributes:
        rvec: ``(3,)`` camera-from-plane rotation (Rodrigues); ``X_cam = R X_plane + t``.
        tvec: ``(3,)`` mm, already moved by ``thickness`` along the target normal,
            away from the camera.
        thickness: mm between the target's face and the plane.
        rms_px: the view's reprojection RMS (px).
        n_points: points of the view.
        covariance: ``(6, 6)`` of ``(rvec, tvec)``: ``sigma^2 (J^T J)^-1`` of the pose
            refinement with the profile held, sigma^2 from the view's residuals.
        image_size: ``(width, height)`` of the view (the profile's).
        object_points: ``(N, 3)`` the view's target points (target frame, mm).
        pixels: ``(N, 2)`` their detected pixels.
        ambiguity: a note when a symmetric target leaves the orientation ambiguous.
    """

    rvec: FloatArray
    tvec: FloatArray
    thickness: float
    rms_px: float
    n_points: int
    covariance: FloatArray
    image_size: tuple[int, int]
    object_points: FloatArray
    pixels: FloatArray
    ambiguity: str | None = None

    @property
    def rotation(self) -> FloatArray:
        """``R`` (3x3), camera from plane."""
        return rotation_matrix(self.rvec)

    @property
    def normal(self) -> FloatArray:
        """The plane's z axis in the camera frame (``R e_z``)."""
        return self.rotation[:, 2]

    @property
    def distance_mm(self) -> float:
        """Distance from the camera centre to the plane (mm)."""
        return abs(float(self.normal @ self.tvec))

    @property
    def away(self) -> float:
        """+1 when the plane's z axis points away from the camera, -1 when towards it."""
        return 1.0 if float(self.normal @ self.tvec) >= 0 else -1.0

    @property
    def view_points(self) -> FloatArray:
        """``(N, 3)`` the view's target points in the plane's frame (the face above it)."""
        out = np.array(self.object_points, dtype=np.float64)
        out[:, 2] -= self.away * self.thickness
        return out

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(X0, Y0, X1, Y1)``: the bounding box of the view's target points (mm)."""
        lo = self.object_points[:, :2].min(axis=0)
        hi = self.object_points[:, :2].max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    @property
    def pose_sigma(self) -> FloatArray:
        """``(6,)`` 1 sigma of ``(rvec, tvec)`` (rad, mm)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (arrays as lists)."""
        return {
            "format": PLANE_FORMAT,
            "format_version": PLANE_FORMAT_VERSION,
            "rvec": self.rvec.tolist(),
            "tvec": self.tvec.tolist(),
            "thickness": self.thickness,
            "rms_px": self.rms_px,
            "n_points": self.n_points,
            "covariance": self.covariance.tolist(),
            "image_size": list(self.image_size),
            "object_points": self.object_points.tolist(),
            "pixels": self.pixels.tolist(),
            "ambiguity": self.ambiguity,
        }

    @classmethod
    def from_dict(cls, data: Any) -> Plane:
        """Read :meth:`to_dict`'s document, every field checked.

        Raises:
            InvalidInputError: not a plane document, or a field missing, of the wrong
                shape, not finite, out of bounds, or (``covariance``) not symmetric
                positive semi-definite; the message names the field.
        """
        if not isinstance(data, dict):
            raise InvalidInputError(f"a plane must be a JSON object, got {type(data).__name__}")
        if data.get("format") != PLANE_FORMAT:
            raise InvalidInputError(f"not an undistort plane (format {shown(data.get('format'))})")
        if data.get("format_version") != PLANE_FORMAT_VERSION:
            raise InvalidInputError(
                f"unsupported plane format_version {shown(data.get('format_version'))}"
            )
        missing = [k for k in _FIELDS if k not in data]
        if missing:
            raise InvalidInputError(f"plane is missing {', '.join(map(repr, missing))}")
        n = _count(data["n_points"])
        obj = _array(data["object_points"], "object_points", (n, 3))
        ambiguity = data["ambiguity"]
        if ambiguity is not None and (
            not isinstance(ambiguity, str) or len(ambiguity) > MAX_NOTE_CHARS
        ):
            raise InvalidInputError(
                f"plane ambiguity must be null or a text of at most {MAX_NOTE_CHARS} characters"
            )
        plane = cls(
            rvec=_array(data["rvec"], "rvec", (3,)),
            tvec=_array(data["tvec"], "tvec", (3,)),
            thickness=_number(data["thickness"], "thickness", -MAX_THICKNESS_MM, MAX_THICKNESS_MM),
            rms_px=_number(data["rms_px"], "rms_px", 0.0, MAX_COORDINATE),
            n_points=n,
            covariance=_covariance(data["covariance"]),
            image_size=_size(data["image_size"]),
            object_points=obj,
            pixels=_array(data["pixels"], "pixels", (n, 2)),
            ambiguity=ambiguity,
        )
        if not np.all(obj[:, 2] == 0.0):
            raise InvalidInputError("plane object_points must be planar target points (Z = 0)")
        if not float(plane.normal @ plane.tvec) != 0.0:
            raise InvalidInputError("plane tvec lies in the plane through the camera centre")
        return plane

    def to_json(self, indent: int | None = 2) -> str:
        import json

        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_json(cls, text: str | bytes) -> Plane:
        """Parse the JSON document, every number bounded first (:func:`calib.jsonread.load_json`)."""
        return cls.from_dict(load_json(text, "plane", max_numbers=6 * MAX_PLANE_POINTS + 64))


@dataclass(frozen=True)
class PlanePoints:
    """Points mapped between raw pixels and a plane, with their 1 sigma.

    Attributes:
        points: ``(..., 2)`` plane coordinates in mm (:func:`pixels_to_plane`) or raw
            pixels (:func:`plane_to_pixels`); NaN where not ``valid``.
        valid: ``(...)`` True where the mapping exists: the pixel's ray meets the plane
            in front of the camera within the lens's valid field (or, the other way,
            the plane point projects).
        sigma: ``(..., 2)`` 1 sigma along x and y (mm, or px), or None when no
            uncertainty was asked for.
        covariance: ``(..., 2, 2)`` the full covariance (mm^2 or px^2), or None.
        sources: what the sigma covers (``"profile"``, ``"pose"``, ``"pixel"``).
    """

    points: FloatArray
    valid: NDArray[np.bool_]
    sigma: FloatArray | None = None
    covariance: FloatArray | None = None
    sources: tuple[str, ...] = ()


@dataclass(frozen=True)
class PlaneLengths:
    """Distances on a plane between pairs of raw pixels (:func:`calib.planes.measure.lengths_on_plane`).

    Attributes:
        length: ``(...)`` mm; NaN where not ``valid``.
        valid: ``(...)`` True where both ends' rays meet the plane.
        sigma: ``(...)`` 1 sigma of each length (mm), or None when not asked for.
        sources: what the sigma covers (``"profile"``, ``"pose"``, ``"pixel"``).
    """

    length: FloatArray
    valid: NDArray[np.bool_]
    sigma: FloatArray | None = None
    sources: tuple[str, ...] = ()


_FIELDS = (
    "rvec",
    "tvec",
    "thickness",
    "rms_px",
    "n_points",
    "covariance",
    "image_size",
    "object_points",
    "pixels",
    "ambiguity",
)


def _count(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_PLANE_POINTS:
        raise InvalidInputError(
            f"plane n_points must be an integer in [1, {MAX_PLANE_POINTS}], got {shown(value)}"
        )
    return value


def _number(value: Any, name: str, lo: float, hi: float) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not math.isfinite(value)
        or not lo <= value <= hi
    ):
        raise InvalidInputError(
            f"plane {name} must be a number in [{lo:g}, {hi:g}], got {shown(value)}"
        )
    return float(value)


def _array(value: Any, name: str, shape: tuple[int, ...]) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"plane {name} must be an array of numbers") from exc
    if arr.shape != shape:
        raise InvalidInputError(f"plane {name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all() or np.abs(arr).max(initial=0.0) > MAX_COORDINATE:
        raise InvalidInputError(
            f"plane {name} must be finite numbers of at most {MAX_COORDINATE:g} in size"
        )
    return arr


def _covariance(value: Any) -> FloatArray:
    m = _array(value, "covariance", (6, 6))
    scale = float(np.max(np.abs(m)))
    if np.max(np.abs(m - m.T)) > _COV_TOLERANCE * scale:
        raise InvalidInputError("plane covariance must be symmetric")
    m = 0.5 * (m + m.T)
    if np.linalg.eigvalsh(m)[0] < -_COV_TOLERANCE * scale:
        raise InvalidInputError(
            "plane covariance must be positive semi-definite (a variance is never negative)"
        )
    return m


def _size(value: Any) -> tuple[int, int]:
    try:
        return checked_size(tuple(value) if isinstance(value, list) else value, "plane image_size")
    except TypeError as exc:  # pragma: no cover - checked_size names the value
        raise InvalidInputError("plane image_size must be [width, height]") from exc
