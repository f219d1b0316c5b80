"""``GET /cameras/{id}/report``: the calibration report of a profile version as HTML.

The report (:func:`calib.report.make_report`) is drawn from what the store
keeps: the version's profile document, and when the version came from a
calibration job, the job's full result, its correspondences (the stored
detections of its images, or its points file) and its first image with the
target found. An imported profile gets the pictures a profile alone gives.
The camera's measuring planes whose pose is of that version (the planes follow
the active version, so for the active version, every plane that did not fail to
follow it) get one metric-view figure each.

A version is immutable; its report changes only with its planes: it is cached in
memory (LRU, bounded in bytes) and served with an ETag of the version's content
and its planes' documents.
"""

from __future__ import annotations

import hashlib
from typing import Any

from fastapi import APIRouter, Request, Response

from calib.cache import BoundedLRU
from calib.calibration import CalibrationResult, ModelComparison
from calib.calibration.results import result_from_dict
from calib.profiles.plausible import stored_profile
from calib.targets import Detection, View, decode_image, views_from_detections
from service.api.etags import NOT_MODIFIED, IfNoneMatch, not_modified
from service.api.params import ERRORS, CameraPath, VersionQuery
from service.deps import StoreDep
from service.options import CalibrationOptions
from service.records import POINTS, Job, ProfileVersion, StoredPlane
from service.store import Store

router = APIRouter(prefix="/cameras/{camera_id}", tags=["reports"])

HTML = "text/html; charset=utf-8"
#: Byte limit of the in-memory cache of rendered reports (a report is ~0.5-2 MB).
REPORT_CACHE_BYTES = 64 * 2**20
#: Bumped when the report's drawing changes, so cached copies and ETags go stale.
REPORT_REVISION = "3"


def new_report_cache() -> BoundedLRU[bytes]:
    """The app's cache of rendered reports (made by :func:`service.main.create_app`)."""
    return BoundedLRU(REPORT_CACHE_BYTES, len)


def report_cache(request: Request) -> BoundedLRU[bytes]:
    cache: BoundedLRU[bytes] = request.app.state.reports
    return cache


@router.get(
    "/report",
    response_class=Response,
    responses={
        **ERRORS,
        200: {"content": {"text/html": {"schema": {"type": "string"}}}, "description": "HTML"},
        **NOT_MODIFIED,
    },
)
def get_report(
    camera_id: CameraPath,
    request: Request,
    store: StoreDep,
    version: VersionQuery = None,
    if_none_match: IfNoneMatch = None,
) -> Response:
    """The calibration report of the active (or given) version: one HTML page, images inline."""
    record = store.get_profile(camera_id, version)
    planes = version_planes(store, record)
    etag = report_etag(record, planes)
    headers = {"ETag": etag, "X-Profile-Version": str(record.version), "Cache-Control": "no-cache"}
    unchanged = not_modified(if_none_match, headers)
    if unchanged is not None:
        return unchanged
    body, _ = report_cache(request).get_or_build(
        etag, lambda: render_report(store, record, planes).encode("utf-8")
    )
    return Response(body, media_type=HTML, headers=headers)


def version_planes(store: Store, record: ProfileVersion) -> list[StoredPlane]:
    """The camera's planes whose pose is of the version ``record``, by name."""
    return [p for p in store.list_planes(record.camera_id) if p.profile_version == record.version]


def report_etag(record: ProfileVersion, planes: list[StoredPlane]) -> str:
    # versions are immutable: the one a version replaced is part of it; planes are not
    shown = ",".join(f"{p.name}={p.sha256}" for p in planes)
    key = (
        f"{record.sha256};{record.calibration_id};{record.previous_version};{shown};"
        f"{REPORT_REVISION}"
    )
    return f'"report-v{record.version}-{hashlib.sha256(key.encode()).hexdigest()[:24]}"'


def render_report(store: Store, record: ProfileVersion, planes: list[StoredPlane]) -> str:
    """The report page of one stored profile version, with ``planes`` (:func:`version_planes`)."""
    from calib.planes import Plane
    from calib.report import make_report

    profile, _ = stored_profile(record.document)
    result: CalibrationResult | ModelComparison | None = None
    views: list[View] | None = None
    image: Any = None
    image_name = ""
    job = store.get_job(record.calibration_id) if record.calibration_id else None
    if job is not None and job.result is not None:
        result = result_from_dict(job.result)
        views, image_name, image = _inputs(store, job)
    source = f"calibration {record.calibration_id}" if record.calibration_id else "imported"
    previous = None
    if record.previous_version is not None:
        replaced = store.get_profile(record.camera_id, record.previous_version)
        previous, _ = stored_profile(replaced.document)
    return make_report(
        profile,
        result=result,
        views=views,
        image=image,
        image_name=image_name,
        previous=previous,
        planes={p.name: Plane.from_dict(p.document) for p in planes},
        planes_note=f"Shown: the camera's stored planes whose pose is of profile version "
        f"{record.version} (planes follow the active version; one that could not follow "
        "it keeps the version it is of, and is shown in that version's report).",
        title=f"{record.camera_id}, profile version {record.version} ({source})",
    ).html()


def _inputs(store: Store, job: Job) -> tuple[list[View], str, Any]:
    """The job's correspondences, and the name and pixels of its first image with the target."""
    if job.input_kind == POINTS:
        from calib.targets.pointsfile import parse_points

        points = store.load_inputs(job.id)[0]
        return list(parse_points(points.data or b"", points.name).views), "", None
    # Each detection is named as this job's upload of the image (a stored detection
    # is shared by every upload of the same bytes, whatever they were called).
    stored = [
        (item, Detection.from_dict(job.detections[item.sha256], name=item.name))
        for item in job.inputs
        if item.sha256 in job.detections
    ]
    board = CalibrationOptions.from_dict(job.options).board()
    views, _ = views_from_detections([d for _, d in stored], board)
    first = next((item for item, d in stored if d.ok), None)
    if first is None:
        return views, "", None
    data = next(i.data for i in store.load_inputs(job.id) if i.position == first.position)
    return views, first.name, decode_image(data or b"", first.name)
