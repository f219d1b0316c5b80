"""The calibration profile: what a camera needs to be undistorted.

A profile is the lens model with its parameters and options, the intrinsics
and the image size it was calibrated for, plus quality figures. Its JSON form
is the one document shared by ``undistort calibrate --out``, the maps/image
commands and the service (``GET/PUT /cameras/{id}/profile``), so a profile
moves between them unchanged.

JSON layout (``format`` and ``format_version`` identify it)::

    {"format": "undistort-profile", "format_version": 1,
     "model": "piecewise", "params": {"f1": .., "d1": .., "f2": ..},
     "options": {"r2": .., "segments": 2},
     "intrinsics": {"alpha": .., "gamma": .., "beta": .., "u0": .., "v0": ..},
     "image_size": [width, height],
     "quality": {"rms": .., "J": .., "N": .., ...},
     "covariance": {"parameters": ["alpha", .., "f2"], "matrix": [[..]],
                    "sigma_px": .., "coverage": [[u, v], ..]}}

``covariance`` (optional; profiles written before it existed, or read from
OpenCV/ROS YAML, have none) is what projection uncertainty needs
(:mod:`calib.checks.uncertainty`, docs/conventions.md "Projection uncertainty").
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray, Intrinsics, resized_pixels
from calib.errors import InvalidInputError, InvalidParameterError
from calib.jsonread import load_json, shown
from calib.jsonsafe import json_safe
from calib.models import LensModel, make_model

PROFILE_FORMAT = "undistort-profile"


PROFILE_FORMAT_VERSION = 1

#: The intrinsics' names, in the order a covariance lists them first.
INTRINSIC_NAMES = ("alpha", "gamma", "beta", "u0", "v0")

#: The most vertices of a covariance's coverage polygon (a calibration's hull is
#: simplified to it; every point of a trust check is tested against each edge).
MAX_COVERAGE_VERTICES = 64

#: The largest plausible observation noise, px (no corner detector is this far off).
MAX_SIGMA_PX = 100.0

#: Relative tolerance of the covariance's symmetry and of its smallest eigenvalue.
_COV_TOLERANCE = 1e-9


def coverage_hull(points: FloatArray) -> FloatArray:
    """The convex hull ``(K, 2)`` of pixels ``(N, 2)``, at most :data:`MAX_COVERAGE_VERTICES`.

    A hull of more vertices is simplified to a subset of them, so a little inside it:
    the coverage never claims pixels the data do not cover.
    """
    hull = cv2.convexHull(np.asarray(points, dtype=np.float32)).reshape(-1, 2)
    tolerance = 0.25
    while len(hull) > MAX_COVERAGE_VERTICES:
        hull = cv2.approxPolyDP(hull.reshape(-1, 1, 2), tolerance, True).reshape(-1, 2)
        tolerance *= 2
    return hull.astype(np.float64)


@dataclass(frozen=True)
class ParameterCovariance:
    """The refinement's covariance of the intrinsics and lens parameters.

    Attributes:
        parameters: names in the order of ``matrix``: ``alpha, gamma, beta, u0,
            v0``, then the model's ``param_names`` and, for models whose ``r2``
            option follows the data, ``"r2"``.
        matrix: ``(M, M)`` covariance ``sigma^2 [(J^T J)^-1]`` of those
            parameters with the board poses marginalised (the block of the
            inverse, i.e. the inverse Schur complement).
        sigma_px: the observation noise estimated from the (inlier) residuals,
            px per coordinate; ``matrix`` already includes it.
        coverage: ``(K, 2)`` convex hull (pixels, counter-clockwise) of every
            observed corner: the region the data covers.
        dof: the degrees of freedom of ``sigma_px`` (2 inliers - parameters);
            None in profiles written before it was stored.
    """

    parameters: tuple[str, ...]
    matrix: FloatArray
    sigma_px: float
    coverage: FloatArray
    dof: int | None = None

    def __post_init__(self) -> None:
        """Check the structure: names, matrix, polygon and noise.

        The matrix finite, symmetric and positive semi-definite, the polygon small and
        finite, the noise plausible (:meth:`matches` checks the names against a model).
        """
        n = len(self.parameters)
        if n > 64 or not all(isinstance(p, str) and len(p) <= 32 for p in self.parameters):
            raise InvalidInputError(
                f"covariance parameters must be at most 64 names, got {shown(self.parameters)}"
            )
        m = np.asarray(self.matrix, dtype=np.float64)
        hull = np.asarray(self.coverage, dtype=np.float64)
        if m.shape != (n, n) or not np.isfinite(m).all():
            raise InvalidInputError(
                f"covariance matrix must be a finite {n}x{n} array for {n} parameters, "
                f"got shape {m.shape}"
            )
        scale = float(np.max(np.abs(m))) if m.size else 0.0
        if np.max(np.abs(m - m.T), initial=0.0) > _COV_TOLERANCE * scale:
            raise InvalidInputError("covariance matrix must be symmetric")
        m = 0.5 * (m + m.T)
        if m.size and np.linalg.eigvalsh(m)[0] < -_COV_TOLERANCE * scale:
            raise InvalidInputError(
                "covariance matrix must be positive semi-definite (a variance is never "
                f"negative); its smallest eigenvalue is {np.linalg.eigvalsh(m)[0]:.3g}"
            )
        if (
            hull.ndim != 2
            or hull.shape[1] != 2
            or not 3 <= len(hull) <= MAX_COVERAGE_VERTICES
            or not np.isfinite(hull).all()
        ):
            raise InvalidInputError(
                f"covariance coverage must be a polygon of 3 to {MAX_COVERAGE_VERTICES} finite "
                f"(u, v), got shape {hull.shape}"
            )
        sigma = self.sigma_px
        if (
            isinstance(sigma, bool)
            or not isinstance(sigma, int | float | np.floating)
            or not 0.0 <= sigma <= MAX_SIGMA_PX
        ):
            raise InvalidInputError(
                f"covariance sigma_px must be a number of 0 to {MAX_SIGMA_PX:g} px, "
                f"got {shown(sigma)}"
            )
        object.__setattr__(self, "parameters", tuple(self.parameters))
        object.__setattr__(self, "matrix", m)
        object.__setattr__(self, "coverage", hull)
        object.__setattr__(self, "sigma_px", float(sigma))

    def matches(self, model: LensModel) -> str | None:
        """Why these parameters are not ``model``'s, or None when they are.

        They are the intrinsics, the model's parameters, and ``r2`` for a model with that
        option.
        """
        expected = (*INTRINSIC_NAMES, *model.param_names)
        names = self.parameters
        if names in (expected, (*expected, "r2")) and not (
            names[-1] == "r2" and "r2" not in model.options
        ):
            return None
        return (
            f"profile covariance is over {shown(list(names), 200)}, which does not match the "
            f"model's parameters {list(expected)}"
        )

    def covers(self, pixels: FloatArray) -> NDArray[np.bool_]:
        """``(...)`` mask of the pixels ``(..., 2)`` inside :attr:`coverage` (edges included).

        One edge at a time, so the memory is that of the pixels whatever the polygon.
        """
        p = np.asarray(pixels, dtype=np.float64)
        a = self.coverage
        b = np.roll(a, -1, axis=0)
        left = np.ones(p.shape[:-1], dtype=bool)
        right = np.ones(p.shape[:-1], dtype=bool)
        with np.errstate(invalid="ignore"):
            for (ax, ay), (bx, by) in zip(a, b, strict=True):
                # z of (b - a) x (p - a): one sign all round inside a convex polygon
                cross = (bx - ax) * (p[..., 1] - ay) - (by - ay) * (p[..., 0] - ax)
                left &= cross >= 0
                right &= cross <= 0
        out: NDArray[np.bool_] = (left | right) & np.isfinite(p).all(axis=-1)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "parameters": list(self.parameters),
            "matrix": self.matrix.tolist(),
            "sigma_px": self.sigma_px,
            "coverage": self.coverage.tolist(),
            **({} if self.dof is None else {"dof": self.dof}),
        }

    @classmethod
    def from_dict(cls, data: Any) -> ParameterCovariance:
        """Raises InvalidInputError naming the malformed field."""
        if not isinstance(data, dict):
            raise InvalidInputError("profile covariance must be an object")
        try:
            return cls(
                tuple(data["parameters"]),
                np.asarray(data["matrix"], dtype=np.float64),
                data["sigma_px"],
                np.asarray(data["coverage"], dtype=np.float64),
                None if data.get("dof") is None else int(data["dof"]),
            )
        except KeyError as exc:
            raise InvalidInputError(f"profile covariance is missing {exc.args[0]!r}") from exc
        except (TypeError, ValueError, OverflowError) as exc:
            if isinstance(exc, InvalidInputError):
                raise
            raise InvalidInputError(
                f"malformed profile covariance: {shown(str(exc), 200)}"
            ) from exc


def _degrees(value: Any) -> float | None:
    """A finite angle of a profile's quality, or None (absent, null or not a number)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


@dataclass(frozen=True)
class CoveredField:
    """The field a profile is trusted over: the region its calibration's corners covered.

    Attributes:
        covered: ``(N,)`` mask of the raw pixels asked about inside the corners' coverage
            hull (:meth:`ParameterCovariance.covers`); None without pixels, or for a profile
            with no coverage (OpenCV/ROS imports, profiles written before it).
        sentence: one ASCII line saying how far from the axis the corners reached beside the
            image corners' angle; None when the profile's quality does not say.
    """

    covered: NDArray[np.bool_] | None
    sentence: str | None


@dataclass(frozen=True)
class Profile:
    """A calibrated camera: intrinsics, lens model and image size (width, height).

    ``covariance`` is None for profiles that carry no uncertainty information
    (older profiles, OpenCV/ROS YAML imports).
    """

    intrinsics: Intrinsics
    model: LensModel
    image_size: tuple[int, int]
    quality: dict[str, Any] = field(default_factory=dict)
    covariance: ParameterCovariance | None = None

    def __post_init__(self) -> None:
        w, h = self.image_size
        if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
            raise InvalidParameterError(
                f"image_size must be two positive integers, got {self.image_size!r}"
            )

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    def intrinsics_for(self, width: int, height: int) -> Intrinsics:
        """The intrinsics of this camera when its images are resized to ``width x height``.

        With the pixel-centre origin (docs/conventions.md) a resize by ``s`` maps
        ``u`` to ``(u + 0.5) s - 0.5``. The lens model, in normalized units, is unchanged.

        A size of another aspect ratio is scaled too (an anisotropic resize); it is far more
        often a crop or another sensor mode, which :meth:`resize_warning` says.
        """
        K = self.intrinsics
        if (width, height) == self.image_size:
            return K
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            K.alpha * sx,
            K.gamma * sx,
            K.beta * sy,
            (K.u0 + 0.5) * sx - 0.5,
            (K.v0 + 0.5) * sy - 0.5,
        )

    def resize_warning(self, width: int, height: int) -> str | None:
        """What to tell a user asking for ``width x height`` of this camera, or None.

        None for the profile's size or a uniform resize (to a pixel of rounding); else a
        sentence saying that x and y are scaled differently.
        """
        w, h = self.image_size
        if min(abs(width - w * height / h), abs(height - h * width / w)) <= 1:
            return None
        return (
            f"{width}x{height} is not a uniform resize of the profile's {w}x{h} (x scaled by "
            f"{width / w:.4g}, y by {height / h:.4g}): correct only for an image resized so; "
            "a crop or another sensor mode needs its own calibration"
        )

    def covered_field(
        self, pixels: ArrayLike | None = None, size: tuple[int, int] | None = None
    ) -> CoveredField:
        """The field the profile is trusted over: which raw pixels its corners covered.

        ``pixels`` ``(N, 2)`` are of an image of ``size`` (default the profile's; another is
        the camera's image resized to it). The angles are the quality's ``points_angle_deg`` (the farthest corner's ray) and
        ``corners_angle_deg`` (the image corners'), as :meth:`field_figures
        <calib.calibration.results.CalibrationResult.field_figures>` stores them.

        Example:
            >>> from calib.camera import Intrinsics
            >>> from calib.models import make_model
            >>> p = Profile(Intrinsics(500, 0, 500, 319.5, 239.5), make_model("r2r4"),
            ...             (640, 480), {"points_angle_deg": 30.0, "corners_angle_deg": 38.7})
            >>> p.covered_field([[0, 0]]).sentence
            'calibration corners reached 30.0 deg from the axis; the image corners are at 38.7 deg'
            >>> p.covered_field([[0, 0]]).covered is None  # no coverage hull: not known
            True
        """
        covered = None
        if pixels is not None and self.covariance is not None:
            w, h = size or self.image_size
            native = resized_pixels(
                np.asarray(pixels, dtype=np.float64).reshape(-1, 2),
                (self.width / w, self.height / h),
            )
            covered = self.covariance.covers(native)
        reached = _degrees(self.quality.get("points_angle_deg"))
        corners = _degrees(self.quality.get("corners_angle_deg"))
        sentence = None
        if reached is not None:
            at = "not known" if corners is None else f"at {corners:.1f} deg"
            sentence = (
                f"calibration corners reached {reached:.1f} deg from the axis; "
                f"the image corners are {at}"
            )
        return CoveredField(covered, sentence)

    def to_dict(self) -> dict[str, Any]:
        out = {
            "format": PROFILE_FORMAT,
            "format_version": PROFILE_FORMAT_VERSION,
            **self.model.to_dict(),
            "intrinsics": self.intrinsics.to_dict(),
            "image_size": list(self.image_size),
            "quality": json_safe(self.quality),
        }
        if self.covariance is not None:
            out["covariance"] = self.covariance.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Any) -> Profile:
        """Parse the JSON layout above.

        Raises:
            InvalidInputError: not a profile document, or a field missing or malformed.
            UnknownModelError / InvalidParameterError: bad model or parameters.
        """
        if not isinstance(data, dict):
            raise InvalidInputError(f"a profile must be a JSON object, got {type(data).__name__}")
        if data.get("format", PROFILE_FORMAT) != PROFILE_FORMAT:
            raise InvalidInputError(
                f"not an undistort profile (format {shown(data.get('format'))})"
            )
        version = data.get("format_version", PROFILE_FORMAT_VERSION)
        if version != PROFILE_FORMAT_VERSION:
            raise InvalidInputError(f"unsupported profile format_version {shown(version)}")
        for key in ("model", "params", "intrinsics", "image_size"):
            if key not in data:
                raise InvalidInputError(f"profile is missing {key!r}")
        size = data["image_size"]
        if (
            not isinstance(size, list | tuple)
            or len(size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in size)
        ):
            raise InvalidInputError(
                f"profile image_size must be [width, height] integers, got {shown(size)}"
            )
        if not isinstance(data["intrinsics"], dict):
            raise InvalidInputError("profile intrinsics must be an object")
        options = data.get("options") or {}
        if not isinstance(options, dict) or not isinstance(data["params"], dict):
            raise InvalidInputError("profile params and options must be objects")
        model = make_model(data["model"], data["params"], **options)
        quality = data.get("quality") or {}
        covariance = data.get("covariance")
        return cls(
            Intrinsics.from_dict(data["intrinsics"]),
            model,
            (int(size[0]), int(size[1])),
            dict(quality) if isinstance(quality, dict) else {},
            None if covariance is None else ParameterCovariance.from_dict(covariance),
        )

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_json(cls, text: str | bytes) -> Profile:
        """Parse the JSON document, every number bounded first (:func:`calib.jsonread.load_json`)."""
        return cls.from_dict(load_json(text, "profile"))

    def save(self, path: str | Path) -> None:
        """Write the JSON document atomically (a temporary file, then rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_json() + "\n")
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path) -> Profile:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise InvalidInputError(f"cannot read profile {str(path)!r}: {exc.strerror}") from exc
        return cls.from_json(text)
