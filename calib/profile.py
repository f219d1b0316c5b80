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
     "quality": {"rms": .., "J": .., "N": .., ...}}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calib.camera import Intrinsics
from calib.errors import InvalidInputError, InvalidParameterError
from calib.models import LensModel, make_model

PROFILE_FORMAT = "undistort-profile"
PROFILE_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Profile:
    """A calibrated camera: intrinsics, lens model and image size (width, height)."""

    intrinsics: Intrinsics
    model: LensModel
    image_size: tuple[int, int]
    quality: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        w, h = self.image_size
        if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0):
            raise InvalidParameterError(f"image_size must be two positive integers, got {self.image_size!r}")

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": PROFILE_FORMAT,
            "format_version": PROFILE_FORMAT_VERSION,
            **self.model.to_dict(),
            "intrinsics": self.intrinsics.to_dict(),
            "image_size": list(self.image_size),
            "quality": _json_safe(self.quality),
        }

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
            raise InvalidInputError(f"profile image_size must be [width, height] integers, got {size!r}")
        if not isinstance(data["intrinsics"], dict):
            raise InvalidInputError("profile intrinsics must be an object")
        options = data.get("options") or {}
        if not isinstance(options, dict) or not isinstance(data["params"], dict):
            raise InvalidInputError("profile params and options must be objects")
        model = make_model(data["model"], data["params"], **options)
        quality = data.get("quality") or {}
        return cls(
            Intrinsics.from_dict(data["intrinsics"]),
            model,
            (int(size[0]), int(size[1])),
            dict(quality) if isinstance(quality, dict) else {},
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
