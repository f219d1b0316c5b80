"""Image dimensions read from the file header, before anything is decoded.

So a decompression bomb (a small PNG, BMP or TIFF declaring 50000 x 50000
pixels) is refused without allocating it. Pillow reads the header of every
format it knows (PNG, JPEG, BMP, TIFF, WebP, GIF, PNM, ...) without decoding
the pixels; formats it does not know are still bounded by OpenCV's own decoder
limit (``OPENCV_IO_MAX_IMAGE_PIXELS``, whose refusal becomes a 422).
"""

from __future__ import annotations

import io
import threading
import warnings

from PIL import Image, UnidentifiedImageError

from service.errors import TooLargeError

#: Pillow's own bomb check (Image.MAX_IMAGE_PIXELS) would hide the declared size; it is
#: lifted while a header is read, under this lock (nothing here decodes pixels with Pillow).
_pillow_limit = threading.Lock()


def image_dimensions(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from the image header, None if Pillow does not know the format."""
    try:
        with _pillow_limit, warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            kept, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
            try:
                with Image.open(io.BytesIO(data)) as image:  # reads the header only
                    width, height = image.size
            finally:
                Image.MAX_IMAGE_PIXELS = kept
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError):
        return None
    return int(width), int(height)


def check_image_pixels(data: bytes, name: str, max_pixels: int) -> None:
    """Refuse an image whose header declares more than ``max_pixels`` pixels (413)."""
    size = image_dimensions(data)
    if size is not None and size[0] * size[1] > max_pixels:
        raise TooLargeError(
            f"image {name!r} is {size[0]}x{size[1]} = {size[0] * size[1]} pixels, over the limit "
            f"of {max_pixels} pixels"
        )
