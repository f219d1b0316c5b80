"""Two profile versions of a camera compared: what the diff route and the camera page show."""

from __future__ import annotations

from calib.checks.diff import DEFAULT_GRID, ProjectionDiff, projection_diff
from service.errors import NotFoundError
from service.maps_service import MapsService


def version_diff(
    maps: MapsService,
    camera_id: str,
    to_version: int | None,
    from_version: int | None,
    size: tuple[int, int] | None = None,
    grid: tuple[int, int] = DEFAULT_GRID,
) -> tuple[int, int, ProjectionDiff]:
    """``(from, to, diff)`` of ``from_version`` (default: the one ``to_version``
    replaced) to ``to_version`` (default: the active one).

    Raises:
        NotFoundError: no such version, or no ``from`` and ``to`` replaced none.
    """
    to_record, to_profile = maps.profile(camera_id, to_version)
    if from_version is None:
        from_version = to_record.previous_version
        if from_version is None:
            raise NotFoundError(
                f"version {to_record.version} of camera {camera_id!r} replaced no version; "
                "give 'from'"
            )
    from_record, from_profile = maps.profile(camera_id, from_version)
    diff = projection_diff(from_profile, to_profile, size, grid)
    return from_record.version, to_record.version, diff
