"""Reading a job's uploads: file names, images decoded once and checked, points files.

Every per-job bound (count, pixels per image and in all, one common size, points)
is checked here, before anything is stored.
"""

from __future__ import annotations

import re
from collections import Counter
from typing import Any

from fastapi import UploadFile
from numpy.typing import NDArray

from calib.errors import InputTooLargeError
from calib.targets import common_image_size, decode_image
from calib.targets.pointsfile import PointsFile, parse_points
from service.errors import TooLargeError, UnprocessableError
from service.imageinfo import check_size, image_header, looks_whole
from service.records import Upload
from service.settings import Settings

_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def upload_name(given: str | None, default: str) -> str:
    """An uploaded file's name as it is kept (at most 255 characters; no control characters)."""
    name = (given or default)[:255]
    if _CONTROL.search(name):
        raise UnprocessableError(f"file name {name!r} has control characters")
    return name


def read_images(
    files: list[UploadFile],
    settings: Settings,
    max_images: int,
    what: str = "calibration",
    setting: str = "UNDISTORT_MAX_IMAGES",
    keep_pixels: int = 0,
) -> tuple[list[Upload], list[tuple[str, NDArray[Any]]] | None]:
    """The uploaded images of a job, checked (count, pixels per image and in all, one
    common size) before anything is stored, from their headers where the format is
    known (:func:`service.imageinfo.image_header`): the request decodes no pixels but
    those it answers from (``keep_pixels``) and those of formats known only by decoding.

    Args:
        max_images: the most images, and ``setting`` the variable that says so.
        what: the job's name in the errors ("calibration", "verification").
        keep_pixels: the decoded images are returned too while they hold at most this
            many pixels in all (a check answered at once); past it they are dropped.

    Returns:
        ``(uploads, decoded)``; ``decoded`` is None past ``keep_pixels``.
    """
    if len(files) > max_images:
        raise TooLargeError(
            f"{len(files)} images is over the limit of {max_images} per {what} ({setting})"
        )
    names = [upload_name(f.filename, f"image{i}") for i, f in enumerate(files)]
    repeated = {n: c for n, c in Counter(names).items() if c > 1}
    if repeated:
        given = ", ".join(f"{n!r} {c} times" for n, c in repeated.items())
        raise UnprocessableError(
            f"image file names must be distinct, as each names its view in the results: {given}"
        )
    uploads, sizes = [], []
    decoded: list[tuple[str, NDArray[Any]]] | None = []
    pixels = 0
    for name, f in zip(names, files, strict=True):
        data = f.file.read()
        if not data:
            raise UnprocessableError(f"image {name!r} is empty")
        header = image_header(data)
        size = None if header is None else (header.width, header.height)
        check_size(size, name, settings.max_image_pixels)
        keep = (
            decoded is not None and size is not None and pixels + size[0] * size[1] <= keep_pixels
        )
        image = None
        if header is None or not header.decodable or keep or not looks_whole(data, header):
            # a format known by its header alone is decoded by the job (its pixels are
            # the job's work, not the request's); the others are decoded here, and bounded
            image = decode_image(data, name)
            size = (image.shape[1], image.shape[0])
            check_size(size, name, settings.max_image_pixels)
        assert size is not None
        sizes.append((name, size))
        pixels += size[0] * size[1]
        if pixels > settings.max_job_pixels:
            raise TooLargeError(
                f"the images up to {name!r} hold {pixels} pixels, over the limit of "
                f"{settings.max_job_pixels} per {what} (UNDISTORT_MAX_JOB_PIXELS)"
            )
        uploads.append(Upload(name, data))
        if decoded is not None and image is not None and pixels <= keep_pixels:
            decoded.append((name, image))
        else:
            decoded = None
    common_image_size(sizes)  # 422 naming every size, before anything is stored
    return uploads, decoded


def read_points(
    file: UploadFile,
    settings: Settings,
    max_views: int,
    what: str = "calibration",
    setting: str = "UNDISTORT_MAX_IMAGES",
) -> tuple[Upload, PointsFile]:
    """The uploaded points file of a job, bounded by its bytes before it is parsed
    (``max_points_file_bytes``, 413), parsed (422) and held to the per-job bounds while
    it is: views as images (``max_views``, the variable ``setting``), and all their
    points (413).

    Returns:
        ``(upload, parsed)``.
    """
    name = upload_name(file.filename, "points.json")
    limit = settings.max_points_file_bytes
    data = file.file.read(limit + 1)
    if len(data) > limit:
        raise TooLargeError(
            f"points file {name!r} is over the limit of {limit} bytes "
            "(UNDISTORT_MAX_POINTS_FILE_BYTES)"
        )
    try:
        points = parse_points(data, name, settings.max_points, max_views)
    except InputTooLargeError as exc:
        raise TooLargeError(f"{exc} per {what} ({setting}, UNDISTORT_MAX_POINTS)") from exc
    return Upload(name, data), points
