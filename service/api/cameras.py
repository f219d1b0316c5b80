"""``/cameras``: create, list, read and delete cameras."""

from __future__ import annotations

from fastapi import APIRouter, Response

from service.api.params import ERRORS, CameraPath
from service.deps import JobsDep, PageQuery, StoreDep
from service.records import Camera
from service.schemas import CameraCreate, CameraPublic, ErrorBody

router = APIRouter(prefix="/cameras", tags=["cameras"])


def public(camera: Camera) -> CameraPublic:
    return CameraPublic.model_validate(camera, from_attributes=True)


@router.post("", status_code=201, responses={409: {"model": ErrorBody}, 422: {"model": ErrorBody}})
def create_camera(body: CameraCreate, store: StoreDep, response: Response) -> CameraPublic:
    camera = store.create_camera(body.id, body.description)
    response.headers["Location"] = f"/cameras/{camera.id}"
    return public(camera)


@router.get("")
def list_cameras(store: StoreDep, page: PageQuery, response: Response) -> list[CameraPublic]:
    """The cameras by id, a page at a time (``Link: rel="next"`` while there may be more)."""
    cameras = store.list_cameras(limit=page.limit, offset=page.offset)
    page.link_next(response, len(cameras))
    return [public(c) for c in cameras]


@router.get("/{camera_id}", responses=ERRORS)
def get_camera(camera_id: CameraPath, store: StoreDep) -> CameraPublic:
    return public(store.get_camera(camera_id))


@router.delete("/{camera_id}", status_code=204, responses=ERRORS)
def delete_camera(camera_id: CameraPath, jobs: JobsDep) -> Response:
    """Delete the camera with its profiles and calibrations; its running jobs are stopped
    (their servers see them gone within ``UNDISTORT_JOB_POLL_SECONDS``)."""
    jobs.delete_camera(camera_id)
    return Response(status_code=204)
