"""Views: the correspondences of one image of a planar target, and how detections become views.

:func:`detect_images` detects a target in every image, :func:`views_from_detections`
turns the detections into the views a calibration or a check takes (the one place
that decides whether there are enough of them).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from numpy.typing import NDArray

from calib.camera import FloatArray
from calib.errors import CalibrationError, InvalidInputError
from calib.parallel import map_bounded
from calib.progress import Progress
from calib.targets.base import Detection, Target
from calib.targets.images import common_image_size, image_digest

#: An image to detect in: the array, or a call that decodes it when its turn comes
#: (``functools.partial(load_image, path)``), so only the images being detected are
#: held decoded.
ImageSource = NDArray[Any] | Callable[[], NDArray[Any]]


#: Fewest views of a calibration (Zhang's method needs three planes in general position).
MIN_VIEWS = 3


@dataclass(frozen=True)
class View:
    """Correspondences of one view of a planar target.

    Attributes:
        name: the image's name.
        object_points: ``(N, 3)`` target points of this view, Z = 0 (views may
            see different parts of the target).
        image_points: ``(N, 2)`` their pixels in this view.
        sha256: hash of the image the corners come from, when known (the quality
            gate names duplicated images by it).
    """

    name: str
    object_points: FloatArray
    image_points: FloatArray
    sha256: str | None = None


def views_from_detections(
    detections: Sequence[Detection], target: Target, min_views: int = MIN_VIEWS
) -> tuple[list[View], tuple[int, int]]:
    """The views to calibrate on: one per detection that found the target.

    This is the one place that turns detections into views and decides whether
    there are enough of them (the CLI, the service's jobs and its report use it).

    Args:
        detections: one per image, in order; rejected ones are skipped.
        target: the target detected; a view's object points are those of the ids found.
        min_views: fewest views wanted (a calibration needs :data:`MIN_VIEWS`, a check 1).

    Returns:
        ``(views, image_size)``: the views named as their detections, and the
        images' common ``(width, height)``.

    Raises:
        InvalidInputError: no detections, or images of different sizes (listed).
        CalibrationError: fewer than ``min_views`` images with the target
            found, with the reason of every rejected image.
    """
    size = common_image_size([(d.name, d.image_size) for d in detections])
    views = [
        View(d.name, target.object_points_of(d), d.corners)
        for d in detections
        if d.corners is not None
    ]
    if len(views) < min_views:
        rejected = "; ".join(f"{d.name}: {d.reason}" for d in detections if not d.ok)
        raise CalibrationError(
            f"need at least {min_views} images with the {target.kind} {target.pattern_text} "
            f"found, got {len(views)} of {len(detections)}"
            + (f" (rejected: {rejected})" if rejected else "")
        )
    return views, size


def detect_one(target: Target, name: str, source: ImageSource) -> tuple[Detection, str]:
    """The target found in one image, and the image's digest.

    The digest is :func:`calib.targets.images.image_digest`'s; a lazy ``source``
    is decoded here.

    Raises:
        InvalidInputError: an image that cannot be read or decoded, naming it.
    """
    image = source() if callable(source) else source
    return target.detect(image, name), image_digest(image)


def detect_each(
    images: Sequence[tuple[str, ImageSource]],
    target: Target,
    workers: int | None = None,
) -> Iterator[tuple[int, Detection, str]]:
    """``(index, detection, digest)`` of every image, in the order they finish.

    Images are detected on ``workers`` threads (default: every core this process
    may use; OpenCV's detectors release the GIL), at most ``workers`` of them
    decoded at a time.

    Raises:
        InvalidInputError: the first image that cannot be read or decoded.
    """

    def one(item: tuple[str, ImageSource]) -> tuple[Detection, str]:
        return detect_one(target, item[0], item[1])

    for index, (detection, digest) in map_bounded(one, images, workers):
        yield index, detection, digest


def detect_images(
    images: Sequence[tuple[str, ImageSource]],
    target: Target,
    progress: Progress | None = None,
    *,
    workers: int | None = None,
) -> list[Detection]:
    """Detect the target in every image (the detection of every calibration and check).

    Args:
        images: ``(name, image)`` pairs, grayscale ``(H, W)`` or BGR, or ``(name,
            decode)`` with a call that returns the image (decoded when detected).
        target: the target (:func:`calib.targets.make_target`).
        progress: called with ``("detect NAME", fraction)`` as each image is done.
        workers: images detected at once (default: every core, :func:`detect_each`).

    Raises:
        InvalidInputError: no images, images of different sizes (listed), an
            image that cannot be decoded.
    """
    return [d for d, _ in detect_with_digests(images, target, progress, workers=workers)]


def detect_with_digests(
    images: Sequence[tuple[str, ImageSource]],
    target: Target,
    progress: Progress | None = None,
    *,
    workers: int | None = None,
) -> list[tuple[Detection, str]]:
    """:func:`detect_images` with each image's digest beside its detection, in order."""
    if not images:
        raise InvalidInputError("no images given")
    found: list[tuple[Detection, str] | None] = [None] * len(images)
    if progress:
        progress("detect", 0.0)
    for done, (index, detection, digest) in enumerate(detect_each(images, target, workers), 1):
        found[index] = (detection, digest)
        if progress:
            progress(f"detect {detection.name}", done / len(images))
    out = [f for f in found if f is not None]
    common_image_size([(d.name, d.image_size) for d, _ in out])
    return out
