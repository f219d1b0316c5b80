"""Corrected and distorted images: tables from :func:`calib.maps.tables.build_maps` applied by ``cv2.remap``.

:func:`remap_image` applies tables already built (the service's cached ones) with the
pixels of one ``cv2.remap`` call, computed in bands of rows on the library's threads
(:mod:`calib.parallel`), whose helpers stay off the caller's CPU; :func:`undistort_image`
and :func:`distort_image` build the tables and apply them in one call.
"""

from __future__ import annotations

from typing import Any, TypedDict, Unpack

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import Intrinsics
from calib.errors import ShapeError
from calib.maps.tables import Direction, RemapTables, build_maps
from calib.models.base import LensModel
from calib.parallel import run_chunked

#: ``cv2.remap`` interpolations by name, OpenCV's (``INTER_LANCZOS4`` is ``"lanczos4"``);
#: ``"lanczos"`` is accepted for it too (the name the HTTP API first used).
INTERPOLATIONS: dict[str, int] = {
    "nearest": cv2.INTER_NEAREST,
    "linear": cv2.INTER_LINEAR,
    "cubic": cv2.INTER_CUBIC,
    "lanczos4": cv2.INTER_LANCZOS4,
    "lanczos": cv2.INTER_LANCZOS4,
}


_IMAGE_DEPTHS = (np.uint8, np.uint16, np.float32)


class ImageRemap(TypedDict, total=False):
    """The keywords of :func:`undistort_image` and :func:`distort_image`, each optional.

    ``alpha``: free scaling in [0, 1] (see :func:`calib.maps.tables.optimal_new_camera`);
    ``new_camera``: the new camera matrix instead of ``alpha`` (with neither it is the raw
    camera matrix); ``R``: a rectification rotation; ``interpolation``: a ``cv2.INTER_*``
    flag (default linear); ``border_mode``: a ``cv2.BORDER_*`` flag (default constant);
    ``border_value``: the value of border pixels for ``BORDER_CONSTANT`` (default 0).
    """

    alpha: float | None
    new_camera: ArrayLike | None
    R: ArrayLike | None
    interpolation: int
    border_mode: int
    border_value: float


def undistort_image(
    image: NDArray[Any], intrinsics: Intrinsics, model: LensModel, **options: Unpack[ImageRemap]
) -> NDArray[Any]:
    """Correct a raw image through ``cv2.remap`` (``build_maps`` direction ``"undistort"``).

    Args:
        image: ``(H, W)`` or ``(H, W, C)``, any channel count, uint8, uint16 or float32.
        intrinsics: the camera matrix of the raw image.
        model: its lens model.
        **options: :class:`ImageRemap`'s keywords (``alpha``, ``new_camera``, ``R``,
            ``interpolation``, ``border_mode``, ``border_value``).

    Returns:
        The corrected image, same shape and dtype. Pixels with no valid source
        are border pixels.

    Raises:
        ShapeError: not an image array of a supported depth.
    """
    return _remap_image(image, intrinsics, model, "undistort", **options)


def distort_image(
    image: NDArray[Any], intrinsics: Intrinsics, model: LensModel, **options: Unpack[ImageRemap]
) -> NDArray[Any]:
    """Render the raw (distorted) view of an ideal image (``build_maps`` direction ``"distort"``).

    Args:
        image: the ideal undistorted image of camera ``new_camera`` (or the one
            ``alpha`` gives, or the raw camera matrix), ``(H, W)`` or ``(H, W, C)``,
            uint8, uint16 or float32. The raw image has the same size.
        intrinsics: the camera matrix of the raw image.
        model: its lens model.
        **options: as for :func:`undistort_image`.

    Returns:
        The distorted image, same shape and dtype.

    Raises:
        ShapeError: not an image array of a supported depth.
    """
    return _remap_image(image, intrinsics, model, "distort", **options)


def _remap_image(
    image: NDArray[Any],
    intrinsics: Intrinsics,
    model: LensModel,
    direction: Direction,
    *,
    alpha: float | None = None,
    new_camera: ArrayLike | None = None,
    R: ArrayLike | None = None,
    interpolation: int = cv2.INTER_LINEAR,
    border_mode: int = cv2.BORDER_CONSTANT,
    border_value: float = 0.0,
) -> NDArray[Any]:
    _check_image(image)
    size = (image.shape[1], image.shape[0])
    tables = build_maps(
        intrinsics,
        model,
        size,
        new_camera=new_camera,
        alpha=alpha,
        R=R,
        direction=direction,
        valid=False,
    )
    return remap_image(image, tables, interpolation, border_mode, border_value)


def _check_image(image: object) -> None:
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
        shape = getattr(image, "shape", None)
        raise ShapeError(f"image must be a non-empty (H, W) or (H, W, C) array, got shape {shape}")
    if image.dtype not in _IMAGE_DEPTHS:
        raise ShapeError(f"image dtype must be uint8, uint16 or float32, got {image.dtype}")


#: Output pixels per band of :func:`remap_image`: under the size at which OpenCV splits
#: one remap over its own threads (``dst.total() / 2**16`` stripes), so a band runs
#: whole on the thread that takes it.
REMAP_BAND_PIXELS = (1 << 16) - 1


def _remap_rows(
    start: int,
    stop: int,
    src: NDArray[Any],
    map1: NDArray[Any],
    map2: NDArray[Any] | None,
    out: NDArray[Any],
    interpolation: int,
    border_mode: int,
    border_value: float,
) -> None:
    """``cv2.remap`` of the output rows ``[start, stop)`` into those rows of ``out``."""
    band = out[start:stop]
    got = cv2.remap(
        src,
        map1[start:stop],
        None if map2 is None else map2[start:stop],
        interpolation,
        dst=band,
        borderMode=border_mode,
        borderValue=border_value,
    )
    if got.ctypes.data != band.ctypes.data:  # OpenCV answered in an array of its own
        band[...] = got.reshape(band.shape)


def remap_image(
    image: NDArray[Any],
    tables: RemapTables[Any],
    interpolation: int = cv2.INTER_LINEAR,
    border_mode: int = cv2.BORDER_CONSTANT,
    border_value: float = 0.0,
) -> NDArray[Any]:
    """``cv2.remap`` of an image through tables already built (e.g. cached ones).

    The same pixels as one ``cv2.remap`` call, computed in bands of output rows
    shared out by :mod:`calib.parallel` (its threads, ``NUMBA_NUM_THREADS``), as the
    tables are. OpenCV's own thread pool wakes its helpers on the caller's CPU
    when no CPU is idle; beside a CPU-bound process its 1080p colour remap then
    takes about what one thread takes (docs/benchmarks.md, "What the kernels' profile
    found").

    Any channel count: OpenCV's remap takes at most 4 channels at once with
    some interpolations, so wider images go through in chunks of 4.
    """
    _check_image(image)
    src = np.ascontiguousarray(image)
    if src.ndim == 2 or src.shape[2] <= 4:
        rows, cols = tables.map1.shape[:2]
        out = np.empty((rows, cols, *src.shape[2:]), src.dtype)
        args = (src, tables.map1, tables.map2, out, interpolation, border_mode, border_value)
        run_chunked(_remap_rows, rows, args, max(1, REMAP_BAND_PIXELS // cols), compiled=False)
        return out
    chunks = [
        remap_image(src[:, :, c : c + 4], tables, interpolation, border_mode, border_value)
        for c in range(0, src.shape[2], 4)
    ]
    return np.concatenate(chunks, axis=2)
