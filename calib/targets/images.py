"""Decoding target images: files and encoded bytes to grayscale ``(H, W)`` uint8.

The one place that decodes an image for detection (the CLI, the service's jobs and
its checks), with one set of flags and one message per failure.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.errors import ImageTooLargeError, InvalidInputError
from calib.opencv_errors import describe


def _as_gray(image: NDArray[Any], name: str) -> NDArray[np.uint8]:
    if image.size == 0:
        raise InvalidInputError(f"image {name!r} cannot be decoded (corrupt or not an image)")
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return np.ascontiguousarray(image)


def gray_input(image: NDArray[Any], name: str) -> NDArray[np.uint8]:
    """An image array ``(H, W)`` or ``(H, W, C)`` as contiguous grayscale uint8 ``(H, W)``.

    Raises:
        InvalidInputError: another shape, or an empty image, naming ``name``.
    """
    arr = np.asarray(image)
    if arr.ndim not in (2, 3):
        raise InvalidInputError(
            f"image {name!r} must be (H, W) or (H, W, 3), got shape {arr.shape}"
        )
    return _as_gray(arr, name)


def _read(path: str | Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise InvalidInputError(f"cannot read image {str(path)!r}: {exc.strerror}") from exc


def _decode(data: bytes, name: str, flags: int) -> NDArray[Any]:
    """The one decoder: ``cv2.imdecode`` with one message per failure."""
    if not data:
        raise InvalidInputError(f"image {name!r} is empty")
    buf = np.frombuffer(data, dtype=np.uint8)
    try:
        image = cv2.imdecode(buf, flags)
    except cv2.error as exc:
        if getattr(exc, "func", "") == "validateInputImageSize":  # the decoder's pixel bound
            raise ImageTooLargeError(
                f"image {name!r} is too large to decode: {describe(exc)}"
            ) from exc
        raise InvalidInputError(f"image {name!r} cannot be decoded: {describe(exc)}") from exc
    if image is None or image.size == 0:
        raise InvalidInputError(f"image {name!r} cannot be decoded (corrupt or not an image)")
    return np.asarray(image)


def load_image(path: str | Path) -> NDArray[np.uint8]:
    """Read an image file as grayscale uint8 ``(H, W)`` (for detection).

    Raises:
        InvalidInputError: naming the file when it is missing, unreadable or corrupt.
    """
    return decode_image(_read(path), str(path))


def decode_image(data: bytes, name: str) -> NDArray[np.uint8]:
    """Decode encoded image bytes (PNG, JPEG, ...) as grayscale uint8 ``(H, W)`` (for detection).

    Raises:
        InvalidInputError: naming ``name`` when the bytes are not a decodable image.
    """
    return _as_gray(_decode(data, name, cv2.IMREAD_GRAYSCALE), name)


def load_raw_image(path: str | Path) -> NDArray[Any]:
    """Read an image file as it is stored (channels and depth kept: for correcting it).

    Raises:
        InvalidInputError: naming the file when it is missing, unreadable or corrupt.
    """
    return decode_raw_image(_read(path), str(path))


def decode_raw_image(data: bytes, name: str) -> NDArray[Any]:
    """Decode encoded image bytes as they are stored: ``(H, W)`` or ``(H, W, C)``, any depth.

    Raises:
        InvalidInputError: naming ``name`` when the bytes are not a decodable image.
    """
    return _decode(data, name, cv2.IMREAD_UNCHANGED)


def image_digest(image: NDArray[Any]) -> str:
    """The identity of an image for the quality gate's duplicate-image check.

    The one rule, wherever an image comes from (a file, an upload, an array): the
    sha256 of its size and its grayscale pixels as detection sees them, so two
    copies of one picture are the same image however they were encoded or named.

    Raises:
        InvalidInputError: an array that is not an image.
    """
    gray = gray_input(image, "image")
    digest = hashlib.sha256(f"{gray.shape[1]}x{gray.shape[0]}:".encode())
    digest.update(gray.tobytes())
    return digest.hexdigest()


def common_image_size(sizes: Sequence[tuple[str, tuple[int, int]]]) -> tuple[int, int]:
    """The one ``(width, height)`` of ``(name, (width, height))`` pairs (names may repeat).

    Raises:
        InvalidInputError: no images, or images of different sizes: the size most of them
            have (the first image's on a tie) and each image of another size, by name.
    """
    items = list(sizes)
    if not items:
        raise InvalidInputError("no images given")
    counts = Counter(tuple(s) for _, s in items)
    if len(counts) != 1:
        (cw, ch), n = counts.most_common(1)[0]  # most_common keeps first-seen order on ties
        odd = ", ".join(f"{name} is {w}x{h}" for name, (w, h) in items if (w, h) != (cw, ch))
        raise InvalidInputError(
            f"images have different sizes: {n} of {len(items)} are {cw}x{ch}, but {odd}; "
            "one calibration needs one size"
        )
    w, h = items[0][1]
    return int(w), int(h)
