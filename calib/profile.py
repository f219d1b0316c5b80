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

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidInputError, InvalidParameterError
from calib.jsonsafe import json_safe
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


def _finite_numbers(values: Any, source: str, count: int) -> list[float]:
    if not isinstance(values, list) or len(values) != count:
        raise InvalidInputError(f"{source} must be a list of {count} numbers, got {values!r}"[:300])
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
            raise InvalidInputError(f"{source} must hold finite numbers, got {v!r}")
        out.append(float(v))
    return out


def _image_size(width: Any, height: Any, source: str) -> tuple[int, int]:
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (width, height)):
        raise InvalidInputError(
            f"{source}: image_width and image_height must be positive integers, "
            f"got {width!r}, {height!r}"
        )
    return int(width), int(height)


def _intrinsics_from(rows: int, cols: int, data: list[float], source: str) -> Intrinsics:
    if (rows, cols) != (3, 3):
        raise InvalidInputError(f"{source}: camera_matrix must be 3x3, got {rows}x{cols}")
    try:
        return Intrinsics.from_matrix([data[0:3], data[3:6], data[6:9]])
    except (InvalidParameterError, ValueError) as exc:
        raise InvalidInputError(f"{source}: bad camera_matrix: {exc}") from exc


def _distortion_vector(rows: int, cols: int, coeffs: list[float], source: str) -> list[float]:
    if 1 not in (rows, cols):
        raise InvalidInputError(
            f"{source}: distortion_coefficients must be a vector, got {rows}x{cols}"
        )
    return coeffs


def _text(text: str | bytes, source: str) -> str:
    if isinstance(text, bytes):
        try:
            return text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidInputError(f"{source} is not UTF-8 text") from exc
    return text


# OpenCV's own YAML goes through cv2.FileStorage, both ways.


def to_opencv_yaml(profile: Profile) -> str:
    """The profile as OpenCV FileStorage YAML (``camera_matrix``, ``distortion_coefficients``).

    Written by ``cv2.FileStorage`` itself, so OpenCV reads it back; the camera's
    skew is kept in the matrix, the RMS as ``avg_reprojection_error``.

    Raises:
        InvalidInputError: the model is not expressible as (k1, k2, p1, p2, k3).
    """
    coeffs = _plumb_bob(profile, "OpenCV YAML")
    fs = cv2.FileStorage(
        ".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
    )
    fs.write("image_width", int(profile.width))
    fs.write("image_height", int(profile.height))
    fs.write("camera_matrix", profile.intrinsics.K.astype(np.float64))
    fs.write("distortion_coefficients", np.asarray([coeffs], dtype=np.float64))
    rms = profile.quality.get("rms")
    if isinstance(rms, int | float) and not isinstance(rms, bool) and math.isfinite(rms):
        fs.write("avg_reprojection_error", float(rms))
    return str(fs.releaseAndGetString())


def _file_storage(text: str | bytes, source: str) -> Any:
    flags = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
    body = _text(text, source)
    if not body.strip():
        raise InvalidInputError(f"{source} is empty")
    try:
        fs = cv2.FileStorage(body, flags)
    except (cv2.error, SystemError) as exc:
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise InvalidInputError(f"{source} is not valid YAML: {detail}"[:300]) from exc
    if not fs.isOpened() or not fs.root().isMap():
        raise InvalidInputError(f"{source} must be a YAML mapping")
    return fs


def _storage_matrix(fs: Any, key: str, source: str) -> tuple[int, int, list[float]]:
    node = fs.getNode(key)
    if not node.isMap() or not {"rows", "cols", "data"} <= set(node.keys()):
        raise InvalidInputError(f"{source}: {key} must be an !!opencv-matrix with rows, cols, data")
    try:
        mat = node.mat()
    except (cv2.error, SystemError) as exc:
        raise InvalidInputError(f"{source}: {key} is not an OpenCV matrix: {exc}"[:300]) from exc
    if mat is None or mat.ndim != 2 or mat.size > 256:
        raise InvalidInputError(f"{source}: {key} must be an !!opencv-matrix with rows, cols, data")
    data = mat.astype(np.float64).ravel()
    if not np.isfinite(data).all():
        raise InvalidInputError(f"{source}: {key} must hold finite numbers")
    return int(mat.shape[0]), int(mat.shape[1]), data.tolist()


def _storage_int(fs: Any, key: str) -> Any:
    node = fs.getNode(key)
    return int(node.real()) if node.isInt() else (None if node.empty() else node.string() or "?")


def from_opencv_yaml(text: str | bytes) -> Profile:
    """Parse OpenCV FileStorage YAML (as ``cv2.FileStorage`` or our writer makes it).

    Read with ``cv2.FileStorage``. The coefficients become an ``r2r4`` model when
    p1, p2 and k3 are zero, otherwise ``opencv5``; ``image_width``/``image_height``
    are required.

    Raises:
        InvalidInputError: naming the missing or malformed field.
    """
    source = "OpenCV YAML"
    fs = _file_storage(text, source)
    try:
        for key in ("camera_matrix", "distortion_coefficients"):
            if fs.getNode(key).empty():
                raise InvalidInputError(f"{source} is missing {key!r}")
        K = _intrinsics_from(*_storage_matrix(fs, "camera_matrix", source), source)
        coeffs = _distortion_vector(*_storage_matrix(fs, "distortion_coefficients", source), source)
        size = _image_size(
            _storage_int(fs, "image_width"), _storage_int(fs, "image_height"), source
        )
        quality: dict[str, Any] = {}
        rms = fs.getNode("avg_reprojection_error")
        if (rms.isReal() or rms.isInt()) and math.isfinite(rms.real()):
            quality["rms"] = float(rms.real())
    finally:
        fs.release()
    return Profile(K, _from_plumb_bob(coeffs, source), size, quality)


# ROS camera_info YAML (camera_calibration_parsers' layout) goes through PyYAML.


def _yaml() -> Any:
    try:
        import yaml
    except ModuleNotFoundError as exc:  # the library alone has no YAML package
        raise InvalidInputError(
            "ROS camera_info YAML needs PyYAML: pip install 'undistort[ros]'"
        ) from exc
    return yaml


def _ros_matrix(doc: dict[str, Any], key: str, source: str) -> tuple[int, int, list[float]]:
    node = doc.get(key)
    if not isinstance(node, dict) or not {"rows", "cols", "data"} <= set(node):
        raise InvalidInputError(f"{source}: {key} must be a matrix with rows, cols and data")
    rows, cols = node["rows"], node["cols"]
    if not all(
        isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 16 for v in (rows, cols)
    ):
        raise InvalidInputError(f"{source}: {key} has bad rows/cols {rows!r}/{cols!r}")
    return rows, cols, _finite_numbers(node["data"], f"{source}: {key} data", rows * cols)


def to_ros_yaml(profile: Profile, camera_name: str = "camera") -> str:
    """The profile as a ROS ``camera_info`` YAML (``plumb_bob``; identity rectification).

    Raises:
        InvalidInputError: the model is not expressible as plumb_bob.
    """
    coeffs = _plumb_bob(profile, "ROS camera_info (plumb_bob)")
    K = profile.intrinsics.K
    P = np.hstack([K, np.zeros((3, 1))])

    def matrix(m: NDArray[np.float64]) -> dict[str, Any]:
        return {"rows": int(m.shape[0]), "cols": int(m.shape[1]), "data": m.ravel().tolist()}

    doc = {
        "image_width": int(profile.width),
        "image_height": int(profile.height),
        "camera_name": str(camera_name),
        "camera_matrix": matrix(K),
        "distortion_model": "plumb_bob",
        "distortion_coefficients": matrix(np.asarray([coeffs], dtype=np.float64)),
        "rectification_matrix": matrix(np.eye(3)),
        "projection_matrix": matrix(P),
    }
    yaml = _yaml()

    def flow_list(dumper: Any, data: list[Any]) -> Any:  # data: [ ... ] as ROS writes it
        return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)

    dumper: Any = type("_RosDumper", (yaml.SafeDumper,), {})
    dumper.add_representer(list, flow_list)
    return str(yaml.dump(doc, Dumper=dumper, sort_keys=False, allow_unicode=True))


def from_ros_yaml(text: str | bytes) -> Profile:
    """Parse a ROS ``camera_info`` YAML with ``distortion_model: plumb_bob``.

    Raises:
        InvalidInputError: another distortion model, or a missing/malformed field.
    """
    source = "ROS camera_info YAML"
    yaml = _yaml()
    try:
        doc = yaml.safe_load(_text(text, source))
    except yaml.YAMLError as exc:
        raise InvalidInputError(f"{source} is not valid YAML: {exc}"[:300]) from exc
    if not isinstance(doc, dict):
        raise InvalidInputError(f"{source} must be a YAML mapping, got {type(doc).__name__}")
    for key in ("camera_matrix", "distortion_coefficients", "distortion_model"):
        if key not in doc:
            raise InvalidInputError(f"{source} is missing {key!r}")
    if doc["distortion_model"] != "plumb_bob":
        raise InvalidInputError(
            f"{source}: distortion_model {doc['distortion_model']!r} is not supported; "
            "only plumb_bob is"
        )
    K = _intrinsics_from(*_ros_matrix(doc, "camera_matrix", source), source)
    coeffs = _distortion_vector(*_ros_matrix(doc, "distortion_coefficients", source), source)
    size = _image_size(doc.get("image_width"), doc.get("image_height"), source)
    return Profile(K, _from_plumb_bob(coeffs, source), size)


# -- one table of profile formats (the CLI and the service read and write through it) --

#: The formats a profile is read from and written to.
PROFILE_FORMATS: tuple[str, ...] = ("json", "opencv-yaml", "ros-yaml")


def read_profile(data: str | bytes, fmt: str) -> Profile:
    """A profile from a document in ``fmt`` (one of :data:`PROFILE_FORMATS`).

    Raises:
        InvalidInputError: an unknown format, or a document that is not a valid profile.
    """
    readers = {
        "json": Profile.from_json,
        "opencv-yaml": from_opencv_yaml,
        "ros-yaml": from_ros_yaml,
    }
    if fmt not in readers:
        raise InvalidInputError(
            f"profile format must be one of {list(PROFILE_FORMATS)}, got {fmt!r}"
        )
    return readers[fmt](data)


def write_profile(profile: Profile, fmt: str, camera_name: str = "camera") -> str:
    """The document of ``profile`` in ``fmt`` (``camera_name`` is ROS's field).

    Raises:
        InvalidInputError: an unknown format, or a model the format cannot express.
    """
    if fmt == "json":
        return profile.to_json()
    if fmt == "opencv-yaml":
        return to_opencv_yaml(profile)
    if fmt == "ros-yaml":
        return to_ros_yaml(profile, camera_name)
    raise InvalidInputError(f"profile format must be one of {list(PROFILE_FORMATS)}, got {fmt!r}")


def detect_format(data: str | bytes) -> str:
    """The format of a profile document by its content: JSON (``{``), ROS camera_info
    (a ``distortion_model`` field) or else OpenCV FileStorage YAML."""
    body = data.encode("utf-8", "replace") if isinstance(data, str) else data
    if body.lstrip()[:1] in (b"{", b"["):
        return "json"
    return "ros-yaml" if b"distortion_model" in body else "opencv-yaml"


def _checked_format(fmt: str) -> str:
    if fmt not in PROFILE_FORMATS:
        raise InvalidInputError(
            f"profile format must be one of {list(PROFILE_FORMATS)}, got {fmt!r}"
        )
    return fmt


def load_profile(path: str | Path, fmt: str | None = None) -> Profile:
    """Read a profile file: our JSON, OpenCV YAML or ROS camera_info YAML.

    The format is ``fmt`` if given (one of :data:`PROFILE_FORMATS`), else read from
    the content (:func:`detect_format`).

    Raises:
        InvalidInputError: the file cannot be read or is not a valid profile.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise InvalidInputError(f"cannot read profile {str(path)!r}: {exc.strerror}") from exc
    return read_profile(data, _checked_format(fmt) if fmt is not None else detect_format(data))


def save_profile(profile: Profile, path: str | Path, fmt: str | None = None) -> None:
    """Write a profile file in ``fmt`` or the format its name says, atomically.

    ``.yaml``/``.yml`` are OpenCV YAML, ``.ros.yaml``/``.ros.yml`` ROS camera_info
    (its ``camera_name`` the file's stem), anything else our JSON.

    Raises:
        InvalidInputError: the format cannot express the model, or the file cannot be written.
    """
    path = Path(path)
    fmt = output_format(path, fmt)
    text = write_profile(profile, fmt, path.name.split(".")[0])
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text if text.endswith("\n") else text + "\n")
        tmp.replace(path)
    except OSError as exc:
        raise InvalidInputError(f"cannot write profile {str(path)!r}: {exc.strerror}") from exc


def output_format(path: str | Path, fmt: str | None = None) -> str:
    """The format a profile written to ``path`` gets: ``fmt``, else by the file name
    (``.yaml``/``.yml`` OpenCV, ``.ros.yaml``/``.ros.yml`` ROS, otherwise JSON)."""
    if fmt is not None:
        return _checked_format(fmt)
    name = Path(path).name.lower()
    if name.endswith((".ros.yaml", ".ros.yml")):
        return "ros-yaml"
    return "opencv-yaml" if name.endswith((".yaml", ".yml")) else "json"
