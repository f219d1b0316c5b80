"""Image dimensions read from the file header, before anything is decoded.

So a decompression bomb (a small PNG declaring 100000 x 100000 pixels) is
refused without allocating it. Formats not recognised here are still bounded
by OpenCV's own decoder limit (``OPENCV_IO_MAX_IMAGE_PIXELS``).
"""

from __future__ import annotations

import struct

from service.errors import TooLargeError

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (baseline, progressive, lossless, ...), not DHT/JPG/DAC.
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def image_dimensions(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from a PNG or JPEG header, None if not found."""
    if data.startswith(_PNG_SIGNATURE) and len(data) >= 24 and data[12:16] == b"IHDR":
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    if data.startswith(b"\xff\xd8"):
        return _jpeg_dimensions(data)
    return None


def _jpeg_dimensions(data: bytes) -> tuple[int, int] | None:
    i = 2
    n = len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in _SOF_MARKERS:
            if i + 9 > n:
                return None
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return int(w), int(h)
        if length < 2:
            return None
        i += 2 + length
    return None


def check_image_pixels(data: bytes, name: str, max_pixels: int) -> None:
    """Refuse an image whose header declares more than ``max_pixels`` pixels (413)."""
    size = image_dimensions(data)
    if size is not None and size[0] * size[1] > max_pixels:
        raise TooLargeError(
            f"image {name!r} is {size[0]}x{size[1]} = {size[0] * size[1]} pixels, over the limit "
            f"of {max_pixels} pixels"
        )
