"""The JSON points file: pre-extracted correspondences of a planar target.

For targets that are not chessboards (dots, separate squares, a survey). Layout::

    {"image_size": [w, h],
     "object_points": [[X, Y], ...],
     "views": [{"name": "...", "image_points": [[u, v], ...]}, ...]}

The target is planar (Z = 0); ``image_points[k]`` of every view belongs to
``object_points[k]``. Pixels follow the project convention (centre of the
top-left pixel at (0, 0)). :func:`zhang_views` converts Zhang's published data
set (``Model.txt`` and ``data1..5.txt``) into the same views.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib.camera import FloatArray
from calib.errors import InvalidInputError
from calib.results import MAX_IMAGE_SIDE, View


@dataclass(frozen=True)
class PointsFile:
    """A parsed points file: image size, target points ``(N, 2)`` and the views."""

    image_size: tuple[int, int]
    object_points: FloatArray
    views: tuple[View, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "image_size": list(self.image_size),
            "object_points": self.object_points.tolist(),
            "views": [
                {"name": v.name, "image_points": v.image_points.tolist()} for v in self.views
            ],
        }

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() + "\n")


def _point_array(value: Any, where: str, count: int | None = None) -> FloatArray:
    if not isinstance(value, list) or not value:
        raise InvalidInputError(f"{where} must be a non-empty list of [x, y] pairs")
    for k, item in enumerate(value):
        if (
            not isinstance(item, list | tuple)
            or len(item) != 2
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in item)
            or not all(math.isfinite(c) for c in item)
        ):
            raise InvalidInputError(f"{where}[{k}] must be two finite numbers, got {item!r}")
    arr = np.asarray(value, dtype=np.float64)
    if count is not None and len(arr) != count:
        raise InvalidInputError(
            f"{where} has {len(arr)} points but object_points has {count}: "
            "image_points[k] must belong to object_points[k]"
        )
    return arr


def parse_points(data: Any, source: str = "points file") -> PointsFile:
    """Validate a points document.

    Args:
        data: the decoded JSON value, or its text / UTF-8 bytes.
        source: name used in error messages (e.g. the file name).

    Returns:
        A :class:`PointsFile` whose views carry ``(N, 3)`` object points (Z = 0).

    Raises:
        InvalidInputError: naming ``source`` and the offending field.
    """
    if isinstance(data, bytes | bytearray | str):
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InvalidInputError(f"{source}: not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise InvalidInputError(f"{source}: must be a JSON object, got {type(data).__name__}")
    missing = [k for k in ("image_size", "object_points", "views") if k not in data]
    if missing:
        raise InvalidInputError(f"{source}: missing {missing}")
    size = data["image_size"]
    if (
        not isinstance(size, list)
        or len(size) != 2
        or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 < v <= MAX_IMAGE_SIDE for v in size
        )
    ):
        raise InvalidInputError(
            f"{source}: image_size must be [width, height] integers in "
            f"[1, {MAX_IMAGE_SIDE}], got {size!r}"
        )
    obj2 = _point_array(data["object_points"], f"{source}: object_points")
    obj = np.concatenate([obj2, np.zeros((len(obj2), 1))], axis=1)
    views_data = data["views"]
    if not isinstance(views_data, list) or not views_data:
        raise InvalidInputError(f"{source}: views must be a non-empty list")
    views = []
    names: set[str] = set()
    for i, v in enumerate(views_data):
        if not isinstance(v, dict) or "image_points" not in v:
            raise InvalidInputError(f"{source}: views[{i}] must be an object with image_points")
        name = str(v.get("name", f"view{i + 1}"))
        if name in names:
            raise InvalidInputError(f"{source}: duplicate view name {name!r}")
        names.add(name)
        img = _point_array(
            v["image_points"], f"{source}: views[{i}] ({name}) image_points", len(obj)
        )
        views.append(View(name, obj, img))
    return PointsFile((size[0], size[1]), obj2, tuple(views))


def load_points(path: str | Path) -> PointsFile:
    """Read and validate a points file.

    Raises:
        InvalidInputError: unreadable file, invalid JSON or layout (naming the file).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"cannot read points file {str(p)!r}: {exc}") from exc
    return parse_points(text, f"points file {str(p)!r}")


def points_file(
    image_size: tuple[int, int], object_points: FloatArray, views: Sequence[tuple[str, FloatArray]]
) -> PointsFile:
    """Build a points file from ``(N, 2)`` (or ``(N, 3)`` with Z = 0) target points and
    ``(name, (N, 2) pixels)`` views, validated like a parsed one."""
    obj = np.asarray(object_points, dtype=np.float64)
    if obj.ndim == 2 and obj.shape[1] == 3:
        if np.any(obj[:, 2] != 0):
            raise InvalidInputError("object points must be planar (Z = 0)")
        obj = obj[:, :2]
    doc = {
        "image_size": [int(image_size[0]), int(image_size[1])],
        "object_points": obj.tolist(),
        "views": [{"name": n, "image_points": np.asarray(p).tolist()} for n, p in views],
    }
    return parse_points(doc)


def zhang_views(folder: str | Path, image_size: tuple[int, int] = (640, 480)) -> PointsFile:
    """Zhang's data set (``Model.txt`` + ``data1..N.txt``) as a points file.

    ``Model.txt`` holds 4 corners (8 numbers) per square, one square a line, in
    inches; ``dataK.txt`` the matching pixels of view K in the same order.

    Raises:
        InvalidInputError: files missing or not 8 numbers per line.
    """
    folder = Path(folder)
    model = _numbers(folder / "Model.txt")
    files = sorted(
        folder.glob("data*.txt"), key=lambda f: int("".join(c for c in f.stem if c.isdigit()) or 0)
    )
    if not files:
        raise InvalidInputError(f"no data*.txt files in {str(folder)!r}")
    return points_file(image_size, model, [(f.stem, _numbers(f)) for f in files])


def _numbers(path: Path) -> FloatArray:
    try:
        arr = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as exc:
        raise InvalidInputError(f"cannot read {str(path)!r}: {exc}") from exc
    if arr.shape[1] % 2:
        raise InvalidInputError(
            f"{str(path)!r}: expected pairs of numbers per line, got {arr.shape[1]}"
        )
    return arr.reshape(-1, 2)
