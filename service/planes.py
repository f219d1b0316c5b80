"""What the service does with a measurement plane besides storing it (issue 25).

A plane is estimated from one view (the target found in an image, or a points
file's view) with the camera's profile fixed (:func:`calib.planes.estimate_plane`).
When another profile version becomes active the store estimates every plane of
the camera again from the view the plane keeps (:func:`reestimate`), and records
the change at the plane's corners (:func:`calib.planes.plane_change`). Nothing
here touches the database; the mathematics is :mod:`calib.planes`'.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from calib.errors import CalibError, InvalidInputError
from calib.jsonsafe import json_safe
from calib.planes import Plane, estimate_plane, plane_change, refit_plane
from calib.profiles import Profile
from calib.profiles.plausible import stored_profile
from calib.targets import target_from_dict
from service.records import IMAGES, InputKind

#: Planes a camera may have. Each is estimated again whenever the camera's active version
#: changes, in the transaction that changes it: about 60-90 ms a plane of 54 points on the
#: 2-core test machine, so at most about 1.5 s more for the activation or the calibration's end.
MAX_PLANES = 16
#: Re-estimations a plane keeps in its history (the oldest are dropped).
MAX_HISTORY = 100
#: What a plane's name may look like: as a camera id, 1-64 of A-Z a-z 0-9 . _ -.
PLANE_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"
#: The thickest target a plane takes, mm (a plane under a 1 m block is no conveyor's).
MAX_THICKNESS_MM = 1000.0


@dataclass(frozen=True)
class PlaneOptions:
    """How a plane was estimated, kept with it so that it is estimated again alike.

    Attributes:
        thickness: the target's thickness, mm (the plane is its face moved this far
            along its normal, away from the camera).
        max_rms_px: the RMS above which the view gives no pose (None: the library's).
        target: :meth:`calib.targets.base.Target.to_dict` of the target found in an
            image (None for a points file: its object points are given).
        input_kind: where the view came from, an image or a points file.
    """

    thickness: float = 0.0
    max_rms_px: float | None = None
    target: dict[str, Any] | None = None
    input_kind: InputKind = IMAGES

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlaneOptions:
        return cls(
            thickness=float(data.get("thickness", 0.0)),
            max_rms_px=None if data.get("max_rms_px") is None else float(data["max_rms_px"]),
            target=data.get("target"),
            input_kind=data.get("input_kind", IMAGES),
        )


def estimate(
    profile: Profile, object_points: np.ndarray, pixels: np.ndarray, options: PlaneOptions
) -> Plane:
    """The plane of one view with ``profile`` fixed (PlaneError: the view gives no pose)."""
    threshold = {} if options.max_rms_px is None else {"max_rms_px": options.max_rms_px}
    target = None if options.target is None else target_from_dict(options.target)
    return estimate_plane(
        profile, object_points, pixels, thickness=options.thickness, target=target, **threshold
    )


@dataclass(frozen=True)
class Reestimated:
    """A plane estimated again under another profile version: the new plane (None when
    the view gave no pose under it) and the history entry that says so."""

    plane: Plane | None
    entry: dict[str, Any]


def served_profile(document: str) -> Profile | CalibError:
    """A stored version's profile as it is served, or why it cannot be read (once for all
    the planes a new version moves)."""
    try:
        return stored_profile(document)[0]
    except CalibError as exc:
        return exc


def reestimate(
    profile: Profile | CalibError,
    version: int,
    from_version: int,
    document: dict[str, Any],
    options: dict[str, Any],
) -> Reestimated:
    """Estimate a stored plane again from its view under ``profile`` (:func:`served_profile`
    of version ``version``; the plane was of ``from_version``).

    Never raises for what the new profile makes of the view: a view that gives no
    pose (or a profile that cannot be read) is the entry's ``error``, and the plane
    keeps its pose.
    """
    entry: dict[str, Any] = {
        "version": version,
        "from_version": from_version,
        "at": dt.datetime.now(dt.UTC).isoformat(),
    }
    old = Plane.from_dict(document)
    try:
        if isinstance(profile, CalibError):
            raise profile
        if tuple(profile.image_size) != tuple(old.image_size):
            raise InvalidInputError(
                f"the profile is of {profile.width}x{profile.height} pixels, the plane's view "
                f"of {old.image_size[0]}x{old.image_size[1]}"
            )
        threshold = PlaneOptions.from_dict(options).max_rms_px
        new = refit_plane(profile, old, **({} if threshold is None else {"max_rms_px": threshold}))
        change = plane_change(old, new, old.extent)
    except CalibError as exc:  # PlaneError among them: the view gives no pose
        reason = getattr(exc, "reason", None)  # PlaneError's
        return Reestimated(None, {**entry, "error": str(exc), "reason": reason})
    return Reestimated(new, {**entry, "change": json_safe(change), "rms_px": new.rms_px})
