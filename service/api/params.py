"""Path, query and form parameters shared by the routers, and their error responses.

Each is written once: the id patterns, the version query, the target form fields.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from fastapi import Form, Path, Query

from calib.models.keys import parse_model_key
from calib.profiles import Profile
from calib.targets import DEFAULT_TARGET, TARGETS, Target, make_target
from service.errors import UnprocessableError
from service.schemas import CAMERA_ID_PATTERN, MAX_VERSION, ErrorBody

#: A job's id (calibrations and verifications): 32 hex digits.
JOB_ID_PATTERN = r"^[0-9a-f]{32}$"

CameraPath = Annotated[str, Path(pattern=CAMERA_ID_PATTERN, description="camera id")]
CalibrationPath = Annotated[str, Path(pattern=JOB_ID_PATTERN, description="calibration id")]
VerificationPath = Annotated[
    str, Path(pattern=JOB_ID_PATTERN, description="verification (or its job's) id")
]
VersionQuery = Annotated[
    int | None,
    Query(ge=1, le=MAX_VERSION, description="profile version (default: the active one)"),
]

#: The errors of a route that names a camera.
ERRORS: dict[int | str, dict[str, Any]] = {404: {"model": ErrorBody}, 422: {"model": ErrorBody}}
#: The errors of a route that queues a job.
QUEUE_ERRORS: dict[int | str, dict[str, Any]] = {
    429: {"model": ErrorBody, "description": "the camera has too many live jobs (Retry-After)"},
    503: {"model": ErrorBody, "description": "the queue is full or the database is down"},
}


#: The target fields of a form with images (calibrations, verifications).
TargetForm = Annotated[
    str | None,
    Form(
        pattern=f"^({'|'.join(TARGETS)})$",
        description=f"the calibration target: {', '.join(TARGETS)} (default {DEFAULT_TARGET})",
    ),
]
PatternForm = Annotated[
    str | None,
    Form(
        max_length=16,
        description="COLSxROWS as OpenCV takes it: inner corners of a chessboard (9x6), "
        "squares of a ChArUco board (11x8), circles of a grid (4x11)",
    ),
]
SquareForm = Annotated[
    float | None,
    Form(
        gt=0,
        allow_inf_nan=False,
        description="square side (chessboard, ChArUco) or circle spacing (grids)",
    ),
]
MarkerForm = Annotated[
    float | None,
    Form(gt=0, allow_inf_nan=False, description="ChArUco marker side (square's units)"),
]
DictionaryForm = Annotated[
    str | None,
    Form(max_length=32, description="ChArUco dictionary, OpenCV's name: DICT_5X5_100, ..."),
]


LegacyForm = Annotated[
    bool,
    Form(description="ChArUco board drawn by OpenCV before 4.6 (layout of even row counts)"),
]


def target_of_form(
    target: str | None,
    pattern: str | None,
    square_size: float | None,
    marker_size: float | None,
    dictionary: str | None,
    legacy: bool = False,
) -> Target:
    """The target a form with images describes (422 naming what is missing or wrong)."""
    if pattern is None or square_size is None:
        raise UnprocessableError("'pattern' (like 9x6) and 'square_size' are required with images")
    return make_target(
        target or DEFAULT_TARGET, pattern, square_size, marker_size, dictionary, legacy
    )


def check_model(model: str, segments: int) -> str:
    """The model key, validated by the one grammar (:mod:`calib.models.keys`): a bad
    key or K is a 422 naming it."""
    spec = parse_model_key(model, segments)
    return spec if isinstance(spec, str) else spec.key


def warning_headers(*texts: str | None) -> dict[str, str]:
    """One ``Warning`` header (RFC 7234, code 299, comma-separated) of the texts given, or
    none: each a quoted string, its quotes and backslashes escaped, control characters as
    spaces, outside Latin-1 as ``?``."""
    values = []
    for text in filter(None, texts):
        quoted = re.sub(r"[\x00-\x1f\x7f]", " ", text.replace("\\", "\\\\").replace('"', '\\"'))
        values.append(f'299 undistort "{quoted.encode("latin-1", "replace").decode("latin-1")}"')
    return {"Warning": ", ".join(values)} if values else {}


def resize_headers(profile: Profile, width: int, height: int) -> dict[str, str]:
    """A ``Warning`` header when the size asked for is not a uniform resize of the
    profile's (:meth:`calib.profiles.Profile.resize_warning`), else none."""
    return warning_headers(profile.resize_warning(width, height))
