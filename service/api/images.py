"""``POST /cameras/{id}/undistort``: a corrected image from a raw one."""

from __future__ import annotations

import json
from typing import Annotated, Literal

import cv2
import numpy as np
from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from calib.maps import INTERPOLATIONS, remap_image
from calib.targets.images import decode_raw_image
from service.api.maps import AlphaQuery
from service.api.params import ERRORS, CameraPath, VersionQuery, resize_headers
from service.api.rules import READS_ONLY, body_limit
from service.deps import MapsDep, SettingsDep
from service.errors import UnprocessableError, UnsupportedMediaTypeError
from service.imageinfo import check_image_pixels
from service.maps_service import MapsRequest, MapsService
from service.schemas import ErrorBody

router = APIRouter(prefix="/cameras/{camera_id}", tags=["images"])

#: The names of calib.maps.INTERPOLATIONS (tests/service/test_api.py checks they agree).
Interpolation = Literal["nearest", "linear", "cubic", "lanczos4", "lanczos"]
ImageFormat = Literal["png", "jpeg"]
_MEDIA = {"png": "image/png", "jpeg": "image/jpeg"}
#: The content of a corrected image's answer (the schema of a 200).
IMAGE_CONTENT = {m: {"schema": {"type": "string", "format": "binary"}} for m in _MEDIA.values()}

IMAGE_BODY = {
    "required": True,
    "content": {
        "image/jpeg": {"schema": {"type": "string", "format": "binary"}},
        "image/png": {"schema": {"type": "string", "format": "binary"}},
        "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {"image": {"type": "string", "format": "binary"}},
                "required": ["image"],
            }
        },
    },
}


async def image_bytes(request: Request) -> tuple[bytes, str]:
    """The uploaded image (raw body or multipart field ``image``) and its name."""
    content_type = request.headers.get("content-type", "")
    if content_type.startswith("multipart/form-data"):
        form = await request.form(max_files=1, max_fields=8)
        field = form.get("image")
        if field is None or isinstance(field, str):
            raise UnprocessableError("multipart body needs a file field 'image'")
        return await field.read(), field.filename or "image"
    if content_type and not content_type.startswith(("image/", "application/octet-stream")):
        raise UnsupportedMediaTypeError(
            f"send the image as the body (image/jpeg, image/png, ...) or as multipart field "
            f"'image', not {content_type!r}"
        )
    return await request.body(), "image"


@router.post(
    "/undistort",
    response_class=Response,
    dependencies=[READS_ONLY, body_limit("max_upload_bytes")],
    openapi_extra={"requestBody": IMAGE_BODY},
    responses={
        **ERRORS,
        200: {
            "content": IMAGE_CONTENT,
            "description": "the corrected image, of the raw image's size (another size than the "
            "profile's scales its intrinsics, as the maps' width and height; another aspect "
            "ratio adds a Warning header); X-Camera-Matrix "
            "(JSON rows) and X-ROI (JSON [x, y, w, h]) give its camera matrix and valid region",
        },
        413: {"model": ErrorBody},
        415: {"model": ErrorBody},
    },
)
async def undistort(
    camera_id: CameraPath,
    request: Request,
    maps: MapsDep,
    settings: SettingsDep,
    alpha: AlphaQuery = None,
    interpolation: Interpolation = "linear",
    format: Annotated[
        ImageFormat | None, Query(description="default: jpeg for a JPEG, else png")
    ] = None,
    quality: Annotated[int, Query(ge=1, le=100, description="JPEG quality")] = 95,
    version: VersionQuery = None,
) -> Response:
    """Correct one image with the active (or given) profile version."""
    data, name = await image_bytes(request)
    out, media_type, version_used, frame = await run_in_threadpool(
        _correct,
        maps,
        settings.max_image_pixels,
        camera_id,
        data,
        name,
        alpha,
        interpolation,
        format,
        quality,
        version,
    )
    return Response(
        out, media_type=media_type, headers={"X-Profile-Version": str(version_used), **frame}
    )


def frame_headers(camera_matrix: np.ndarray, roi: tuple[int, int, int, int]) -> dict[str, str]:
    """The corrected image's camera matrix (JSON rows) and valid ROI (JSON x, y, w, h)."""
    rows = np.asarray(camera_matrix, dtype=np.float64).tolist()
    return {
        "X-Camera-Matrix": json.dumps(rows, separators=(",", ":")),
        "X-ROI": json.dumps([int(v) for v in roi], separators=(",", ":")),
    }


def _correct(
    maps: MapsService,
    max_pixels: int,
    camera_id: str,
    data: bytes,
    name: str,
    alpha: float | None,
    interpolation: str,
    fmt: str | None,
    quality: int,
    version: int | None,
) -> tuple[bytes, str, int, dict[str, str]]:
    record, profile = maps.profile(camera_id, version)
    if not data:
        raise UnprocessableError("the image is empty")
    check_image_pixels(data, name, max_pixels)
    image = decode_raw_image(data, name)
    h, w = image.shape[:2]  # another size is scaled as the maps are (a Warning: another aspect)
    # float32 tables: cv2.remap then interpolates at full precision (with
    # fixed16 tables it rounds source positions to 1/32 pixel).
    cached, _ = maps.maps(record, profile, MapsRequest(w, h, alpha, "undistort", "float32"))
    tables = cached.tables
    corrected = remap_image(image, tables, INTERPOLATIONS[interpolation], cv2.BORDER_CONSTANT)
    encoded, media_type = encode_image(corrected, fmt, data, quality)
    frame = {**frame_headers(tables.camera_matrix, tables.roi), **resize_headers(profile, w, h)}
    return encoded, media_type, record.version, frame


def encode_image(
    corrected: np.ndarray, fmt: str | None, data: bytes, quality: int
) -> tuple[bytes, str]:
    """A corrected image encoded as ``fmt`` (default: JPEG for a JPEG upload ``data``, else
    PNG), and its media type."""
    fmt = fmt or ("jpeg" if data[:2] == b"\xff\xd8" else "png")
    if fmt == "jpeg" and corrected.dtype != np.uint8:
        raise UnprocessableError(
            f"a {corrected.dtype} image cannot be written as JPEG; ask for format=png"
        )
    params = (
        [cv2.IMWRITE_JPEG_QUALITY, quality] if fmt == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    )
    ok, encoded = cv2.imencode("." + ("jpg" if fmt == "jpeg" else "png"), corrected, params)
    if not ok:
        raise UnprocessableError(f"the corrected image cannot be encoded as {fmt}")
    return encoded.tobytes(), _MEDIA[fmt]
