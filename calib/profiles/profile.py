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

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidInputError, InvalidParameterError
from calib.jsonsafe import json_safe
from calib.models import LensModel, make_model

PROFILE_FORMAT = "undistort-profile"


PROFILE_FORMAT_VERSION = 1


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
        m = np.asarray(self.matrix, dtype=np.float64)
        hull = np.asarray(self.coverage, dtype=np.float64)
        n = len(self.parameters)
        if m.shape != (n, n) or not np.isfinite(m).all():
            raise InvalidInputError(
                f"covariance matrix must be a finite {n}x{n} array for {n} parameters, "
                f"got shape {m.shape}"
            )
        if hull.ndim != 2 or hull.shape[1] != 2 or len(hull) < 3 or not np.isfinite(hull).all():
            raise InvalidInputError(
                f"covariance coverage must be a polygon of >= 3 finite (u, v), got {hull.shape}"
            )
        if not (isinstance(self.sigma_px, int | float) and math.isfinite(self.sigma_px)):
            raise InvalidInputError(f"covariance sigma_px must be finite, got {self.sigma_px!r}")
        object.__setattr__(self, "parameters", tuple(str(p) for p in self.parameters))
        object.__setattr__(self, "matrix", 0.5 * (m + m.T))
        object.__setattr__(self, "coverage", hull)
        object.__setattr__(self, "sigma_px", float(self.sigma_px))

    def covers(self, pixels: FloatArray) -> NDArray[np.bool_]:
        """``(...)`` mask of the pixels ``(..., 2)`` inside :attr:`coverage` (edges included)."""
        p = np.asarray(pixels, dtype=np.float64)
        a = self.coverage
        b = np.roll(a, -1, axis=0)
        # z of (b - a) x (p - a) per edge: one sign all round inside a convex polygon.
        cross = (b[:, 0] - a[:, 0]) * (p[..., None, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (
            p[..., None, 0] - a[:, 0]
        )
        with np.errstate(invalid="ignore"):
            out: NDArray[np.bool_] = np.all(cross >= 0, axis=-1) | np.all(cross <= 0, axis=-1)
        return out & np.isfinite(p).all(axis=-1)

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
        except (TypeError, ValueError) as exc:
            if isinstance(exc, InvalidInputError):
                raise
            raise InvalidInputError(f"malformed profile covariance: {exc}") from exc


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
            raise InvalidInputError(f"not an undistort profile (format {data.get('format')!r})")
        version = data.get("format_version", PROFILE_FORMAT_VERSION)
        if version != PROFILE_FORMAT_VERSION:
            raise InvalidInputError(f"unsupported profile format_version {version!r}")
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
                f"profile image_size must be [width, height] integers, got {size!r}"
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
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InvalidInputError(f"profile is not valid JSON: {exc}") from exc
        return cls.from_dict(data)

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
