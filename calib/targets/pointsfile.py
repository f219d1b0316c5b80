"""The JSON points file: pre-extracted correspondences of a planar target.

For targets the image detectors do not cover, or correspondences made elsewhere.
The target is planar (Z = 0), points are ``[X, Y]``, pixels follow the project
convention (centre of the top-left pixel at (0, 0)). Two layouts are read:

Format 1 (no ``format`` key): one object-point list for all views, every view
sees every point and ``image_points[k]`` belongs to ``object_points[k]``::

    {"image_size": [w, h],
     "object_points": [[X, Y], ...],
     "views": [{"name": "...", "image_points": [[u, v], ...]}, ...]}

Format 2 (``"format": 2``): a view may see part of the target. Each view has
either its own ``object_points`` (as many as its ``image_points``), or ``ids``
indexing the top-level ``object_points`` (then optional when every view has its
own)::

    {"format": 2, "image_size": [w, h],
     "object_points": [[X, Y], ...],
     "views": [{"name": "a", "image_points": [[u, v], ...], "ids": [0, 5, ...]},
               {"name": "b", "image_points": [[u, v], ...], "object_points": [[X, Y], ...]}]}

:func:`points_file` builds (and :meth:`PointsFile.save` writes) format 2, with ids
when the views' points come from one target list. :func:`zhang_views` converts
Zhang's published data set (``Model.txt`` and ``data1..5.txt``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calib.camera import MAX_IMAGE_SIDE, FloatArray
from calib.errors import InputTooLargeError, InvalidInputError
from calib.jsonread import load_json, shown
from calib.jsonsafe import finite_or_none
from calib.targets.views import View

#: The layout :meth:`PointsFile.to_dict` writes; :func:`parse_points` reads 1 and 2.
FORMAT = 2
FORMATS = (1, 2)

#: The largest coordinate of a point, pixels or target units (far past any image or board).
MAX_COORDINATE = 1e9

#: The longest view name.
MAX_NAME_CHARS = 255


@dataclass(frozen=True)
class PointsFile:
    """A parsed points file.

    Attributes:
        image_size: ``(width, height)``.
        views: the views, each with its own ``(n, 3)`` object points (Z = 0).
        object_points: ``(N, 2)`` target points the views' ids index, or None.
        ids: per view, the ``(n,)`` ids into ``object_points``, or None per view
            (and None altogether) where the view carries its own object points.
    """

    image_size: tuple[int, int]
    views: tuple[View, ...]
    object_points: FloatArray | None = None
    ids: tuple[np.ndarray | None, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format": FORMAT, "image_size": list(self.image_size)}
        if self.object_points is not None:
            out["object_points"] = self.object_points.tolist()
        views = []
        for k, v in enumerate(self.views):
            item: dict[str, Any] = {"name": v.name, "image_points": v.image_points.tolist()}
            ids = None if self.ids is None else self.ids[k]
            if ids is not None and self.object_points is not None:
                item["ids"] = [int(i) for i in ids]
            else:
                item["object_points"] = v.object_points[:, :2].tolist()
            views.append(item)
        out["views"] = views
        return out

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() + "\n")


_PAIRS = (list, tuple)
_REALS = (int, float)


def _coordinate(value: Any) -> bool:
    """A point's coordinate: a finite number (not a bool) within ±:data:`MAX_COORDINATE`."""
    number = None if isinstance(value, bool) else finite_or_none(value)
    return number is not None and abs(number) <= MAX_COORDINATE


def _point_array(value: Any, where: str, count: int | None = None) -> FloatArray:
    if not isinstance(value, list) or not value:
        raise InvalidInputError(f"{where} must be a non-empty list of [x, y] pairs")
    # the common case at C speed: pairs of plain numbers, then their range as an array
    plain = all(
        type(item) in _PAIRS
        and len(item) == 2
        and type(item[0]) in _REALS
        and type(item[1]) in _REALS
        for item in value
    )
    try:
        arr = np.asarray(value, dtype=np.float64) if plain else None
    except OverflowError:  # an integer no float holds
        arr = None
    if arr is None or not (np.abs(arr) <= MAX_COORDINATE).all():
        for k, item in enumerate(value):  # the first point that is wrong, and why
            if (
                not isinstance(item, list | tuple)
                or len(item) != 2
                or not all(_coordinate(c) for c in item)
            ):
                raise InvalidInputError(
                    f"{where}[{k}] must be two finite numbers within ±{MAX_COORDINATE:g}, "
                    f"got {shown(item)}"
                )
        arr = np.asarray(value, dtype=np.float64)  # numpy scalars and the like
    if count is not None and len(arr) != count:
        raise InvalidInputError(
            f"{where} has {len(arr)} points but object_points has {count}: "
            "image_points[k] must belong to object_points[k]"
        )
    return arr


def _planar(obj2: FloatArray) -> FloatArray:
    return np.concatenate([obj2, np.zeros((len(obj2), 1))], axis=1)


def _id_array(value: Any, where: str, count: int, n_targets: int | None) -> np.ndarray:
    if n_targets is None:
        raise InvalidInputError(f"{where}: ids need the top-level object_points they index")
    if (
        not isinstance(value, list)
        or len(value) != count
        or not all(isinstance(i, int) and not isinstance(i, bool) for i in value)
    ):
        raise InvalidInputError(
            f"{where}: ids must be {count} integers, one per image point, got {shown(value)}"
        )
    ids = np.asarray(value, dtype=np.int64)
    if count and (ids.min() < 0 or ids.max() >= n_targets):
        raise InvalidInputError(f"{where}: ids must lie in 0..{n_targets - 1}")
    if len(np.unique(ids)) != len(ids):
        raise InvalidInputError(f"{where}: ids must not repeat")
    return ids


def parse_points(
    data: Any,
    source: str = "points file",
    max_points: int | None = None,
    max_views: int | None = None,
) -> PointsFile:
    """Validate a points document (format 1 or 2, see the module docstring).

    Text is read by :func:`calib.jsonread.load_json`: every number bounded before it
    is converted, and counted while parsing when ``max_points`` is given.

    Args:
        data: the decoded JSON value, or its text / UTF-8 bytes.
        source: name used in error messages (e.g. the file name).
        max_points: the most image points in all (None: no bound).
        max_views: the most views (None: no bound).

    Returns:
        A :class:`PointsFile` whose views carry ``(n, 3)`` object points (Z = 0).

    Raises:
        InvalidInputError: naming ``source`` and the offending field.
        InputTooLargeError: over ``max_points`` or ``max_views``.
    """
    if isinstance(data, bytes | bytearray | str):
        # a point is 2 numbers, its object point 2 more, its id 1: 4 a point bounds any file
        # whose views hold max_points points (top-level object points at most as many)
        numbers = None if max_points is None else 6 * max_points + 16
        data = load_json(bytes(data) if isinstance(data, bytearray) else data, source, numbers)
    if not isinstance(data, dict):
        raise InvalidInputError(f"{source}: must be a JSON object, got {type(data).__name__}")
    fmt = data.get("format", 1)
    if isinstance(fmt, bool) or fmt not in FORMATS:
        raise InvalidInputError(f"{source}: format must be one of {list(FORMATS)}, got {fmt!r}")
    required = ("image_size", "object_points", "views") if fmt == 1 else ("image_size", "views")
    missing = [k for k in required if k not in data]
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
    obj2 = (
        _point_array(data["object_points"], f"{source}: object_points")
        if "object_points" in data
        else None
    )
    views_data = data["views"]
    if not isinstance(views_data, list) or not views_data:
        raise InvalidInputError(f"{source}: views must be a non-empty list")
    if max_views is not None and len(views_data) > max_views:
        raise InputTooLargeError(
            f"{source}: {len(views_data)} views is over the limit of {max_views}"
        )
    if max_points is not None:
        total = sum(
            len(v["image_points"])
            for v in views_data
            if isinstance(v, dict) and isinstance(v.get("image_points"), list)
        )
        if total > max_points:
            raise InputTooLargeError(
                f"{source} holds {total} image points, over the limit of {max_points}"
            )
    views: list[View] = []
    all_ids: list[np.ndarray | None] = []
    names: set[str] = set()
    for i, v in enumerate(views_data):
        if not isinstance(v, dict) or "image_points" not in v:
            raise InvalidInputError(f"{source}: views[{i}] must be an object with image_points")
        name = v.get("name", f"view{i + 1}")
        if not isinstance(name, str) or not 0 < len(name) <= MAX_NAME_CHARS:
            raise InvalidInputError(
                f"{source}: views[{i}] name must be a text of 1 to {MAX_NAME_CHARS} "
                f"characters, got {shown(name)}"
            )
        if name in names:
            raise InvalidInputError(f"{source}: duplicate view name {name!r}")
        names.add(name)
        where = f"{source}: views[{i}] ({name})"
        ids = None
        if fmt == 1:
            assert obj2 is not None
            img = _point_array(v["image_points"], f"{where} image_points", len(obj2))
            obj = _planar(obj2)
        else:
            img = _point_array(v["image_points"], f"{where} image_points")
            if "object_points" in v and "ids" in v:
                raise InvalidInputError(f"{where}: give object_points or ids, not both")
            if "object_points" in v:
                own = _point_array(v["object_points"], f"{where} object_points")
                if len(own) != len(img):
                    raise InvalidInputError(
                        f"{where}: {len(own)} object_points but {len(img)} image_points"
                    )
                obj = _planar(own)
            elif "ids" in v:
                ids = _id_array(v["ids"], where, len(img), None if obj2 is None else len(obj2))
                assert obj2 is not None
                obj = _planar(obj2[ids])
            else:
                raise InvalidInputError(f"{where}: a format 2 view needs object_points or ids")
        all_ids.append(ids)
        views.append(View(name, obj, img))
    has_ids = any(i is not None for i in all_ids)
    return PointsFile((size[0], size[1]), tuple(views), obj2, tuple(all_ids) if has_ids else None)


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
    image_size: tuple[int, int],
    object_points: FloatArray,
    views: Sequence[tuple[str, FloatArray] | tuple[str, FloatArray, Any]],
) -> PointsFile:
    """Build a points file from target points and views, validated like a parsed one.

    Args:
        image_size: ``(width, height)``.
        object_points: ``(N, 2)`` (or ``(N, 3)`` with Z = 0) target points.
        views: ``(name, (n, 2) pixels)`` for a view of every point in order, or
            ``(name, (n, 2) pixels, (n,) ids)`` for a view of some of them.

    Raises:
        InvalidInputError: a non-planar target or inconsistent views.
    """
    obj = np.asarray(object_points, dtype=np.float64)
    if obj.ndim == 2 and obj.shape[1] == 3:
        if np.any(obj[:, 2] != 0):
            raise InvalidInputError("object points must be planar (Z = 0)")
        obj = obj[:, :2]
    items = []
    for view in views:
        name, pixels = view[0], np.asarray(view[1])
        ids = view[2] if len(view) > 2 else range(len(pixels))
        items.append({"name": name, "image_points": pixels.tolist(), "ids": [int(i) for i in ids]})
    doc = {
        "format": 2,
        "image_size": [int(image_size[0]), int(image_size[1])],
        "object_points": obj.tolist(),
        "views": items,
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
