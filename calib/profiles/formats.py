"""A profile's file formats: our JSON, OpenCV's ``cv2.FileStorage`` YAML and ROS ``camera_info``.

Two distortion vectors are written: OpenCV's (k1, k2, p1, p2, k3) (``plumb_bob`` in ROS),
which holds the ``opencv5`` and ``r2r4`` models, and OpenCV's fisheye (k1, k2, k3, k4)
(``cv2.fisheye``; ``equidistant`` in ROS), which is the ``kannala-brandt`` model. A
fisheye OpenCV YAML names its model twice, as readers look for it: ``fisheye_model: 1``
(what OpenCV's camera_calibration sample writes) and ``distortion_model: fisheye``.
Other models are refused there (see :mod:`calib.profiles.approximate`).
:func:`read_profile` / :func:`write_profile` take a format name of
:data:`PROFILE_FORMATS`, :func:`load_profile` / :func:`save_profile` a path whose
ending names it (``.json``, ``.yaml``/``.yml``, ``.ros.yaml``); both check what they
read (:func:`calib.profiles.plausible.check_profile`). YAML from outside has no anchors
or aliases (an alias bomb is refused, never expanded) and no integer of more than
:data:`calib.jsonread.MAX_INT_DIGITS` digits.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import MAX_IMAGE_SIDE, Intrinsics
from calib.errors import InvalidInputError, InvalidParameterError
from calib.jsonread import MAX_INT_DIGITS, shown
from calib.models import MODELS, LensModel, make_model
from calib.profiles.plausible import check_profile
from calib.profiles.profile import Profile

_PLUMB_BOB = ("k1", "k2", "p1", "p2", "k3")

#: The interchange's two distortion vectors: ``(kind, coefficients)``.
PLUMB_BOB = "plumb_bob"
FISHEYE = "fisheye"

#: The names a document may give OpenCV's fisheye model (``distortion_model``): ours and
#: ROS's (image_pipeline's ``equidistant``, the same (k1, k2, k3, k4)).
_FISHEYE_NAMES = ("fisheye", "equidistant")
#: The names of the (k1, k2, p1, p2, k3) vector.
_PLUMB_BOB_NAMES = ("plumb_bob",)

#: OpenCV's fisheye vector has exactly this many coefficients.
FISHEYE_COEFFICIENTS = 4


def interchange_vector(model: LensModel) -> tuple[str, list[float]] | None:
    """``(kind, coefficients)`` of the OpenCV vector that holds ``model``, or None.

    ``kind`` is :data:`PLUMB_BOB` (``(k1, k2, p1, p2, k3)``) or :data:`FISHEYE`
    (``(k1, k2, k3, k4)``).
    """
    for kind, coeffs in (
        (PLUMB_BOB, model.opencv_coefficients()),
        (FISHEYE, model.fisheye_coefficients()),
    ):
        if coeffs is not None:
            return kind, [float(c) for c in coeffs]
    return None


def _vector_of(profile: Profile, target: str) -> tuple[str, list[float]]:
    vector = interchange_vector(profile.model)
    if vector is None:
        expressible = sorted(m for m, cls in MODELS.items() if cls.opencv_expressible)
        fisheye = sorted(m for m, cls in MODELS.items() if cls.fisheye_expressible)
        raise InvalidInputError(
            f"a {profile.model.id!r} profile cannot be written as {target}: it holds only OpenCV's "
            f"(k1, k2, p1, p2, k3) coefficients, which express the models {expressible}, or "
            f"OpenCV's fisheye (k1, k2, k3, k4), which express {fisheye}; use the JSON profile"
        )
    return vector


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


def _from_vector(kind: str, coeffs: list[float], source: str) -> LensModel:
    """The lens of an OpenCV distortion vector of ``kind`` (:data:`PLUMB_BOB`, :data:`FISHEYE`)."""
    if kind == PLUMB_BOB:
        return _from_plumb_bob(coeffs, source)
    if len(coeffs) != FISHEYE_COEFFICIENTS:
        raise InvalidInputError(
            f"{source}: a fisheye (kannala-brandt) lens has {FISHEYE_COEFFICIENTS} distortion "
            f"coefficients (k1, k2, k3, k4), got {len(coeffs)}"
        )
    return make_model("kannala-brandt", coeffs)


def _vector_kind(name: Any, source: str) -> str:
    """:data:`PLUMB_BOB` or :data:`FISHEYE` of a document's ``distortion_model`` text."""
    if isinstance(name, str) and name.lower() in _FISHEYE_NAMES:
        return FISHEYE
    if isinstance(name, str) and name.lower() in _PLUMB_BOB_NAMES:
        return PLUMB_BOB
    raise InvalidInputError(
        f"{source}: distortion_model {shown(name)} is not supported; only "
        f"{list(_PLUMB_BOB_NAMES + _FISHEYE_NAMES)} are"
    )


def _finite_numbers(values: Any, source: str, count: int) -> list[float]:
    if not isinstance(values, list) or len(values) != count:
        raise InvalidInputError(f"{source} must be a list of {count} numbers, got {shown(values)}")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise InvalidInputError(f"{source} must hold finite numbers, got {shown(v)}")
        out.append(float(v))
    return out


def _image_size(width: Any, height: Any, source: str) -> tuple[int, int]:
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (width, height)):
        raise InvalidInputError(
            f"{source}: image_width and image_height must be positive integers, "
            f"got {shown(width)}, {shown(height)}"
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


def to_opencv_yaml(profile: Profile) -> str:
    """The profile as OpenCV FileStorage YAML (``camera_matrix``, ``distortion_coefficients``).

    Written by ``cv2.FileStorage`` itself, so OpenCV reads it back; the camera's
    skew is kept in the matrix, the RMS as ``avg_reprojection_error``. A
    ``kannala-brandt`` lens is OpenCV's fisheye model: its four coefficients
    (``D`` of ``cv2.fisheye``, a 4x1 matrix as ``cv2.fisheye.calibrate`` returns
    it), with ``fisheye_model: 1`` and ``distortion_model: fisheye``.

    Raises:
        InvalidInputError: the model is not expressible as (k1, k2, p1, p2, k3)
            or as fisheye (k1, k2, k3, k4).
    """
    kind, coeffs = _vector_of(profile, "OpenCV YAML")
    fs = cv2.FileStorage(
        ".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
    )
    fs.write("image_width", int(profile.width))
    fs.write("image_height", int(profile.height))
    if kind == FISHEYE:
        fs.write("fisheye_model", 1)
        fs.write("distortion_model", FISHEYE)
    fs.write("camera_matrix", profile.intrinsics.K.astype(np.float64))
    vector = np.asarray([coeffs], dtype=np.float64)
    fs.write("distortion_coefficients", vector.T if kind == FISHEYE else vector)
    rms = profile.quality.get("rms")
    if isinstance(rms, int | float) and not isinstance(rms, bool) and math.isfinite(rms):
        fs.write("avg_reprojection_error", float(rms))
    return str(fs.releaseAndGetString())


#: A YAML anchor (``&name``) or alias (``*name``) where a value starts.
_ANCHOR = re.compile(r"(?:^|[\s\[{,:])([&*][^\s\[\]{},]+)", re.MULTILINE)

#: What a YAML scalar holds that is no anchor: quoted text and comments.
_NOT_VALUE = re.compile(r"\"(?:[^\"\\\n]|\\.)*\"|'[^'\n]*'|#[^\n]*")


def _no_anchors(body: str, source: str) -> None:
    """Refuse YAML anchors and aliases (``cv2.FileStorage`` reads them as text)."""
    found = _ANCHOR.search(_NOT_VALUE.sub("", body))
    if found:
        raise InvalidInputError(
            f"{source}: YAML anchors and aliases are not accepted, got {shown(found.group(1))}"
        )


def _file_storage(text: str | bytes, source: str) -> Any:
    flags = cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY | cv2.FILE_STORAGE_FORMAT_YAML
    body = _text(text, source)
    if not body.strip():
        raise InvalidInputError(f"{source} is empty")
    _no_anchors(body, source)
    try:
        fs = cv2.FileStorage(body, flags)
    except (cv2.error, SystemError) as exc:
        detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise InvalidInputError(f"{source} is not valid YAML: {shown(detail, 200)}") from exc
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
        raise InvalidInputError(
            f"{source}: {key} is not an OpenCV matrix: {shown(str(exc), 200)}"
        ) from exc
    if mat is None or mat.ndim != 2 or mat.size > 256:
        raise InvalidInputError(f"{source}: {key} must be an !!opencv-matrix with rows, cols, data")
    data = mat.astype(np.float64).ravel()
    if not np.isfinite(data).all():
        raise InvalidInputError(f"{source}: {key} must hold finite numbers")
    return int(mat.shape[0]), int(mat.shape[1]), data.tolist()


def _storage_int(fs: Any, key: str) -> Any:
    node = fs.getNode(key)
    return (
        int(node.real()) if node.isInt() else (None if node.empty() else node.string()[:40] or "?")
    )


def _storage_kind(fs: Any, source: str) -> str:
    """The distortion vector a FileStorage document names (plumb_bob when it names none).

    ``fisheye_model`` (an integer, non-zero for fisheye, as OpenCV's camera_calibration
    sample writes it) and ``distortion_model`` (a name) must agree when both are there.
    """
    kinds = []
    flag = fs.getNode("fisheye_model")
    if not flag.empty():
        if not (flag.isInt() or flag.isReal()) or not math.isfinite(flag.real()):
            raise InvalidInputError(f"{source}: fisheye_model must be 0 or 1")
        kinds.append(FISHEYE if flag.real() != 0 else PLUMB_BOB)
    name = fs.getNode("distortion_model")
    if not name.empty():
        kinds.append(_vector_kind(name.string() if name.isString() else name.real(), source))
    if len(set(kinds)) > 1:
        raise InvalidInputError(
            f"{source}: fisheye_model and distortion_model disagree about the lens model"
        )
    return kinds[0] if kinds else PLUMB_BOB


def from_opencv_yaml(text: str | bytes) -> Profile:
    """Parse OpenCV FileStorage YAML (as ``cv2.FileStorage`` or our writer makes it).

    Read with ``cv2.FileStorage``. A fisheye document (``fisheye_model`` non-zero or
    ``distortion_model: fisheye``/``equidistant``) holds exactly four coefficients and
    becomes ``kannala-brandt``; otherwise the coefficients become an ``r2r4`` model
    when p1, p2 and k3 are zero, else ``opencv5``. ``image_width``/``image_height``
    are required.

    Raises:
        InvalidInputError: naming the missing or malformed field (a fisheye vector of
            another length names its count).
    """
    source = "OpenCV YAML"
    fs = _file_storage(text, source)
    try:
        for key in ("camera_matrix", "distortion_coefficients"):
            if fs.getNode(key).empty():
                raise InvalidInputError(f"{source} is missing {key!r}")
        kind = _storage_kind(fs, source)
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
    return Profile(K, _from_vector(kind, coeffs, source), size, quality)


def _yaml() -> Any:
    try:
        import yaml
    except ModuleNotFoundError as exc:  # the library alone has no YAML package
        raise InvalidInputError(
            "ROS camera_info YAML needs PyYAML: pip install 'undistort[ros]'"
        ) from exc
    return yaml


def _ros_loader(yaml: Any, source: str) -> Any:
    """PyYAML's safe loader without anchors and aliases, its integers bounded in digits."""

    class Loader(yaml.SafeLoader):  # type: ignore[misc]
        def compose_node(self, parent: Any, index: Any) -> Any:
            event = self.peek_event()
            if getattr(event, "anchor", None) is not None:
                raise InvalidInputError(
                    f"{source}: YAML anchors and aliases are not accepted, got "
                    f"{shown(event.anchor)} at line {event.start_mark.line + 1}"
                )
            return super().compose_node(parent, index)

        def bounded_int(self, node: Any) -> Any:
            if len(str(node.value).lstrip("+-").replace("_", "")) > MAX_INT_DIGITS:
                raise InvalidInputError(
                    f"{source}: the integer at line {node.start_mark.line + 1} has more than "
                    f"{MAX_INT_DIGITS} digits"
                )
            return self.construct_yaml_int(node)

    Loader.add_constructor("tag:yaml.org,2002:int", Loader.bounded_int)
    return Loader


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
    """The profile as a ROS ``camera_info`` YAML (identity rectification).

    ``distortion_model: plumb_bob`` with (k1, k2, p1, p2, k3), or ``equidistant`` with
    the four fisheye coefficients of a ``kannala-brandt`` lens (as image_pipeline reads it).

    Raises:
        InvalidInputError: the model is not expressible as plumb_bob or equidistant.
    """
    kind, coeffs = _vector_of(profile, "ROS camera_info (plumb_bob, equidistant)")
    K = profile.intrinsics.K
    P = np.hstack([K, np.zeros((3, 1))])

    def matrix(m: NDArray[np.float64]) -> dict[str, Any]:
        return {"rows": int(m.shape[0]), "cols": int(m.shape[1]), "data": m.ravel().tolist()}

    doc = {
        "image_width": int(profile.width),
        "image_height": int(profile.height),
        "camera_name": str(camera_name),
        "camera_matrix": matrix(K),
        "distortion_model": "equidistant" if kind == FISHEYE else PLUMB_BOB,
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
    """Parse a ROS ``camera_info`` YAML with ``distortion_model: plumb_bob`` or ``equidistant``.

    ``equidistant`` (OpenCV's fisheye model) holds exactly four coefficients and becomes
    ``kannala-brandt``.

    Raises:
        InvalidInputError: another distortion model, or a missing/malformed field (an
            equidistant vector of another length names its count).
    """
    source = "ROS camera_info YAML"
    yaml = _yaml()
    try:
        doc = yaml.load(_text(text, source), Loader=_ros_loader(yaml, source))
    except yaml.YAMLError as exc:
        raise InvalidInputError(f"{source} is not valid YAML: {shown(str(exc), 300)}") from exc
    except RecursionError as exc:
        raise InvalidInputError(f"{source} is nested too deeply") from exc
    if not isinstance(doc, dict):
        raise InvalidInputError(f"{source} must be a YAML mapping, got {type(doc).__name__}")
    for key in ("camera_matrix", "distortion_coefficients", "distortion_model"):
        if key not in doc:
            raise InvalidInputError(f"{source} is missing {key!r}")
    kind = _vector_kind(doc["distortion_model"], source)
    K = _intrinsics_from(*_ros_matrix(doc, "camera_matrix", source), source)
    coeffs = _distortion_vector(*_ros_matrix(doc, "distortion_coefficients", source), source)
    size = _image_size(doc.get("image_width"), doc.get("image_height"), source)
    return Profile(K, _from_vector(kind, coeffs, source), size)


#: The formats a profile is read from and written to.
PROFILE_FORMATS: tuple[str, ...] = ("json", "opencv-yaml", "ros-yaml")


#: Why an imported profile keeps no quality figures (:func:`import_profile`).
IMPORTED_QUALITY = (
    "the document's quality figures (RMS, the quality gate's verdict) are left out: an "
    "imported profile was not fitted or judged here, so it has no verdict of ours"
)


def import_profile(
    data: str | bytes, fmt: str, max_pixels: int | None = None, max_side: int = MAX_IMAGE_SIDE
) -> tuple[Profile, list[str]]:
    """A profile imported into a store of profiles, and what of it was left out.

    As :func:`read_profile`, but the document's quality figures are left out before the
    check (with :data:`IMPORTED_QUALITY` among the warnings): they were not computed by
    the importer, and a verdict of its quality gate is not for a document to claim.

    Raises:
        InvalidInputError: an unknown format, or a document that is not a valid profile.
    """
    profile = _parsed(data, fmt)
    warnings = [IMPORTED_QUALITY] if profile.quality else []
    profile = dataclasses.replace(profile, quality={})
    check_profile(profile, max_pixels, max_side)
    return profile, warnings


def read_profile(
    data: str | bytes, fmt: str, max_pixels: int | None = None, max_side: int = MAX_IMAGE_SIDE
) -> Profile:
    """A profile from a document in ``fmt`` (one of :data:`PROFILE_FORMATS`), checked.

    Every reader of a document from outside comes here or to :func:`import_profile`:
    the service's import, the commands' files. The profile is held to
    :func:`calib.profiles.plausible.check_profile` (``max_pixels`` and ``max_side``
    bound its image).

    Raises:
        InvalidInputError: an unknown format, or a document that is not a valid profile.
    """
    profile = _parsed(data, fmt)
    check_profile(profile, max_pixels, max_side)
    return profile


def _parsed(data: str | bytes, fmt: str) -> Profile:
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
    """The format of a profile document by its content.

    JSON (``{``), OpenCV FileStorage YAML (its matrices are ``!!opencv-matrix``),
    ROS camera_info (a ``distortion_model`` field) or else OpenCV YAML.
    """
    body = data.encode("utf-8", "replace") if isinstance(data, str) else data
    if body.lstrip()[:1] in (b"{", b"["):
        return "json"
    if b"!!opencv-matrix" in body:
        return "opencv-yaml"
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
    """The format a profile written to ``path`` gets.

    ``fmt``, else by the file name (``.yaml``/``.yml`` OpenCV,
    ``.ros.yaml``/``.ros.yml`` ROS, otherwise JSON).
    """
    if fmt is not None:
        return _checked_format(fmt)
    name = Path(path).name.lower()
    if name.endswith((".ros.yaml", ".ros.yml")):
        return "ros-yaml"
    return "opencv-yaml" if name.endswith((".yaml", ".yml")) else "json"
