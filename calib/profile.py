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
(:mod:`calib.uncertainty`, docs/conventions.md "Projection uncertainty").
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
from calib.models import MODELS, LensModel, make_model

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
    """

    parameters: tuple[str, ...]
    matrix: FloatArray
    sigma_px: float
    coverage: FloatArray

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
            "quality": _json_safe(self.quality),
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


def _json_safe(value: Any) -> Any:
    """Replace non-finite floats by None so the document is strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


# -- OpenCV FileStorage YAML and ROS camera_info YAML ------------------------------
#
# Both carry a camera matrix and OpenCV's distortion vector (k1, k2, p1, p2, k3),
# "plumb_bob" in ROS. Only models that are that vector can be written; each
# model says so itself (LensModel.opencv_coefficients).

_PLUMB_BOB = ("k1", "k2", "p1", "p2", "k3")


def _plumb_bob(profile: Profile, target: str) -> list[float]:
    coeffs = profile.model.opencv_coefficients()
    if coeffs is None:
        expressible = sorted(m for m, cls in MODELS.items() if cls.opencv_expressible)
        raise InvalidInputError(
            f"a {profile.model.id!r} profile cannot be written as {target}: it holds only OpenCV's "
            f"(k1, k2, p1, p2, k3) coefficients, which express the models {expressible}; "
            "use the JSON profile"
        )
    return [float(c) for c in coeffs]


def _from_plumb_bob(coeffs: list[float], source: str) -> LensModel:
    """r2r4 when the tangential terms and k3 are zero, otherwise opencv5."""
    if len(coeffs) not in (4, 5, 8, 12, 14):
        raise InvalidInputError(
            f"{source}: distortion coefficients must have 4, 5, 8, 12 or 14 entries, "
            f"got {len(coeffs)}"
        )
    if any(c != 0.0 for c in coeffs[5:]):
        raise InvalidInputError(
            f"{source}: only the first five distortion coefficients (k1, k2, p1, p2, k3) "
            "are supported; "
            f"got non-zero higher terms {coeffs[5:]}"
        )
    values = dict(zip(_PLUMB_BOB, [*coeffs[:5], 0.0][:5], strict=True))
    if values["p1"] == values["p2"] == values["k3"] == 0.0:
        return make_model("r2r4", {"k1": values["k1"], "k2": values["k2"]})
    return make_model("opencv5", values)


def _yaml_number_list(values: Any, source: str, count: int) -> list[float]:
    if not isinstance(values, list) or len(values) != count:
        raise InvalidInputError(f"{source} must be a list of {count} numbers, got {values!r}"[:300])
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
            raise InvalidInputError(f"{source} must hold finite numbers, got {v!r}")
        out.append(float(v))
    return out


def _yaml_matrix(node: Any, source: str) -> tuple[int, int, list[float]]:
    if not isinstance(node, dict) or not {"rows", "cols", "data"} <= set(node):
        raise InvalidInputError(f"{source} must be a matrix with rows, cols and data")
    rows, cols = node["rows"], node["cols"]
    if not all(
        isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 16 for v in (rows, cols)
    ):
        raise InvalidInputError(f"{source} has bad rows/cols {rows!r}/{cols!r}")
    return rows, cols, _yaml_number_list(node["data"], f"{source} data", rows * cols)


def _yaml_image_size(doc: dict[str, Any], source: str) -> tuple[int, int]:
    w, h = doc.get("image_width"), doc.get("image_height")
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (w, h)):
        raise InvalidInputError(
            f"{source}: image_width and image_height must be positive integers, got {w!r}, {h!r}"
        )
    return int(w), int(h)  # type: ignore[arg-type]


def _intrinsics_from(rows: int, cols: int, data: list[float], source: str) -> Intrinsics:
    if (rows, cols) != (3, 3):
        raise InvalidInputError(f"{source}: camera_matrix must be 3x3, got {rows}x{cols}")
    try:
        return Intrinsics.from_matrix([data[0:3], data[3:6], data[6:9]])
    except (InvalidParameterError, ValueError) as exc:
        raise InvalidInputError(f"{source}: bad camera_matrix: {exc}") from exc


def _load_yaml(text: str | bytes, source: str) -> dict[str, Any]:
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    def _matrix(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
        return loader.construct_mapping(node, deep=True)  # type: ignore[arg-type]

    _Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", _matrix)
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidInputError(f"{source} is not UTF-8 text") from exc
    # OpenCV writes "%YAML:1.0", which is not a YAML 1.1 directive.
    lines = text.splitlines()
    if lines and lines[0].startswith("%YAML:"):
        lines = lines[1:]
    try:
        doc = yaml.load("\n".join(lines), Loader=_Loader)
    except yaml.YAMLError as exc:
        raise InvalidInputError(f"{source} is not valid YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise InvalidInputError(f"{source} must be a YAML mapping, got {type(doc).__name__}")
    return doc


def _fmt(values: list[float]) -> str:
    return "[ " + ", ".join(repr(float(v)) for v in values) + " ]"


def to_opencv_yaml(profile: Profile) -> str:
    """The profile as OpenCV FileStorage YAML (``camera_matrix``, ``distortion_coefficients``).

    Readable by ``cv2.FileStorage``; the camera's skew is kept in the matrix.

    Raises:
        InvalidInputError: the model is not expressible as (k1, k2, p1, p2, k3).
    """
    coeffs = _plumb_bob(profile, "OpenCV YAML")
    K = profile.intrinsics.K.reshape(-1).tolist()
    lines = [
        "%YAML:1.0",
        "---",
        f"image_width: {profile.width}",
        f"image_height: {profile.height}",
        "camera_matrix: !!opencv-matrix",
        "   rows: 3",
        "   cols: 3",
        "   dt: d",
        f"   data: {_fmt(K)}",
        "distortion_coefficients: !!opencv-matrix",
        "   rows: 1",
        "   cols: 5",
        "   dt: d",
        f"   data: {_fmt(coeffs)}",
    ]
    rms = profile.quality.get("rms")
    if isinstance(rms, int | float) and math.isfinite(rms):
        lines.append(f"avg_reprojection_error: {float(rms)!r}")
    return "\n".join(lines) + "\n"


def from_opencv_yaml(text: str | bytes) -> Profile:
    """Parse OpenCV FileStorage YAML (as ``cv2.FileStorage`` or our writer makes it).

    The coefficients become an ``r2r4`` model when p1, p2 and k3 are zero,
    otherwise ``opencv5``; ``image_width``/``image_height`` are required.

    Raises:
        InvalidInputError: naming the missing or malformed field.
    """
    source = "OpenCV YAML"
    doc = _load_yaml(text, source)
    for key in ("camera_matrix", "distortion_coefficients"):
        if key not in doc:
            raise InvalidInputError(f"{source} is missing {key!r}")
    K = _intrinsics_from(*_yaml_matrix(doc["camera_matrix"], "camera_matrix"), source)
    rows, cols, coeffs = _yaml_matrix(doc["distortion_coefficients"], "distortion_coefficients")
    if 1 not in (rows, cols):
        raise InvalidInputError(
            f"{source}: distortion_coefficients must be a vector, got {rows}x{cols}"
        )
    quality: dict[str, Any] = {}
    rms = doc.get("avg_reprojection_error")
    if isinstance(rms, int | float) and not isinstance(rms, bool) and math.isfinite(rms):
        quality["rms"] = float(rms)
    return Profile(K, _from_plumb_bob(coeffs, source), _yaml_image_size(doc, source), quality)


def to_ros_yaml(profile: Profile, camera_name: str = "camera") -> str:
    """The profile as a ROS ``camera_info`` YAML (``plumb_bob``; identity rectification).

    Raises:
        InvalidInputError: the model is not expressible as plumb_bob.
    """
    coeffs = _plumb_bob(profile, "ROS camera_info (plumb_bob)")
    K = profile.intrinsics.K
    P = [*K[0].tolist(), 0.0, *K[1].tolist(), 0.0, *K[2].tolist(), 0.0]
    name = json.dumps(str(camera_name))  # a JSON string is a valid YAML scalar
    return (
        f"image_width: {profile.width}\n"
        f"image_height: {profile.height}\n"
        f"camera_name: {name}\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n"
        f"  data: {_fmt(K.reshape(-1).tolist())}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 5\n"
        f"  data: {_fmt(coeffs)}\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n"
        f"  data: {_fmt([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])}\n"
        "projection_matrix:\n  rows: 3\n  cols: 4\n"
        f"  data: {_fmt(P)}\n"
    )


def from_ros_yaml(text: str | bytes) -> Profile:
    """Parse a ROS ``camera_info`` YAML with ``distortion_model: plumb_bob``.

    Raises:
        InvalidInputError: another distortion model, or a missing/malformed field.
    """
    source = "ROS camera_info YAML"
    doc = _load_yaml(text, source)
    for key in ("camera_matrix", "distortion_coefficients", "distortion_model"):
        if key not in doc:
            raise InvalidInputError(f"{source} is missing {key!r}")
    if doc["distortion_model"] != "plumb_bob":
        raise InvalidInputError(
            f"{source}: distortion_model {doc['distortion_model']!r} is not supported; "
            "only plumb_bob is"
        )
    K = _intrinsics_from(*_yaml_matrix(doc["camera_matrix"], "camera_matrix"), source)
    rows, cols, coeffs = _yaml_matrix(doc["distortion_coefficients"], "distortion_coefficients")
    if 1 not in (rows, cols):
        raise InvalidInputError(
            f"{source}: distortion_coefficients must be a vector, got {rows}x{cols}"
        )
    return Profile(K, _from_plumb_bob(coeffs, source), _yaml_image_size(doc, source))
