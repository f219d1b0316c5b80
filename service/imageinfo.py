"""Image dimensions read from the file header, before anything is decoded.

So a decompression bomb (a small PNG, BMP or TIFF declaring 50000 x 50000
pixels) is refused without allocating it. Pillow reads the header of every
format it knows (PNG, JPEG, BMP, TIFF, WebP, GIF, PNM, ...) without decoding
the pixels; the two OpenCV decodes that Pillow does not know, PAM and Radiance HDR,
have text headers read here. A format none of these knows is decoded, and its size
checked after (:func:`check_size` on the decoded array).

:func:`image_header` also says whether OpenCV decodes the format, so an upload can be
checked from its header alone (:mod:`service.api.uploads`): the pixels are decoded
by the job that uses them.
"""

from __future__ import annotations

import io
import threading
import warnings
from dataclasses import dataclass

from PIL import Image, UnidentifiedImageError

from service.errors import TooLargeError

#: Pillow's own bomb check (Image.MAX_IMAGE_PIXELS) would hide the declared size; it is
#: lifted while a header is read, under this lock (nothing here decodes pixels with Pillow).
_pillow_limit = threading.Lock()


#: Pillow's names of the formats OpenCV's imdecode reads too (an upload of these is
#: checked from its header; another format Pillow knows, e.g. GIF, is decoded).
OPENCV_FORMATS = frozenset(
    {"PNG", "JPEG", "MPO", "BMP", "TIFF", "WEBP", "PPM", "JPEG2000", "PAM", "HDR"}
)
#: EXIF orientations that swap width and height (OpenCV applies the orientation).
_TRANSPOSED = frozenset({5, 6, 7, 8})
#: The most header bytes read by the text-header parsers.
_TEXT_HEADER = 4096


@dataclass(frozen=True)
class ImageHeader:
    """What an image file's header says: its size as OpenCV decodes it, and its format."""

    width: int
    height: int
    format: str

    @property
    def decodable(self) -> bool:
        """OpenCV decodes this format (so the header is enough to check an upload)."""
        return self.format in OPENCV_FORMATS


#: The marker a whole file of the format ends with (after it at most :data:`_TAIL` bytes).
_END_MARKERS = {"JPEG": b"\xff\xd9", "MPO": b"\xff\xd9", "PNG": b"IEND"}
_TAIL = 4096


def looks_whole(data: bytes, header: ImageHeader) -> bool:
    """Whether a JPEG or PNG has its end marker near its end (a cut upload has not: it
    is decoded in the request, so its error is a 422 there rather than in the job)."""
    marker = _END_MARKERS.get(header.format)
    if marker is None:
        return True
    end = data.rfind(marker)
    return end >= 0 and end >= len(data) - _TAIL


def image_header(data: bytes) -> ImageHeader | None:
    """The header of ``data``, None if no reader here knows the format."""
    return _pam_header(data) or _hdr_header(data) or _pillow_header(data)


def image_dimensions(data: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from the image header, None if the format is unknown here."""
    header = image_header(data)
    return None if header is None else (header.width, header.height)


def _pillow_header(data: bytes) -> ImageHeader | None:
    try:
        with _pillow_limit, warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            kept, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
            try:
                with Image.open(io.BytesIO(data)) as image:  # reads the header only
                    width, height = image.size
                    fmt = str(image.format or "")
                    orientation = image.getexif().get(0x0112) if fmt in ("JPEG", "MPO") else None
            finally:
                Image.MAX_IMAGE_PIXELS = kept
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError):
        return None
    if orientation in _TRANSPOSED:
        width, height = height, width
    return ImageHeader(int(width), int(height), fmt)


def _pam_header(data: bytes) -> ImageHeader | None:
    """Netpbm PAM (``P7``): ``WIDTH w`` and ``HEIGHT h`` lines before ``ENDHDR``."""
    if not data.startswith(b"P7\n"):
        return None
    fields: dict[bytes, bytes] = {}
    for line in data[:_TEXT_HEADER].split(b"\n")[1:]:
        if line.strip() == b"ENDHDR":
            return _sized(fields.get(b"WIDTH"), fields.get(b"HEIGHT"), "PAM")
        key, _, value = line.strip().partition(b" ")
        fields[key] = value.strip()
    return None


def _hdr_header(data: bytes) -> ImageHeader | None:
    """Radiance HDR: ``#?RADIANCE`` (or ``#?RGBE``), lines, a blank line, then
    ``-Y h +X w`` (or another of the eight orientations)."""
    if not data.startswith((b"#?RADIANCE", b"#?RGBE")):
        return None
    _, blank, rest = data[:_TEXT_HEADER].partition(b"\n\n")
    words = rest.split(b"\n", 1)[0].split() if blank else []
    if len(words) != 4:
        return None
    axes = {words[0][1:]: words[1], words[2][1:]: words[3]}
    return _sized(axes.get(b"X"), axes.get(b"Y"), "HDR")


def _sized(width: bytes | None, height: bytes | None, fmt: str) -> ImageHeader | None:
    """A header from two decimal fields (ASCII digits, at most 9: a bound, not a parse)."""
    if not width or not height:
        return None
    if not (width.isdigit() and height.isdigit() and len(width) <= 9 and len(height) <= 9):
        return None
    return ImageHeader(int(width), int(height), fmt)


def check_image_pixels(data: bytes, name: str, max_pixels: int) -> None:
    """Refuse an image whose header declares more than ``max_pixels`` pixels (413)."""
    check_size(image_dimensions(data), name, max_pixels)


def check_size(size: tuple[int, int] | None, name: str, max_pixels: int) -> None:
    """Refuse an image of ``size`` (from its header or decoded) over ``max_pixels`` (413)."""
    if size is not None and size[0] * size[1] > max_pixels:
        raise TooLargeError(
            f"image {name!r} is {size[0]}x{size[1]} = {size[0] * size[1]} pixels, over the limit "
            f"of {max_pixels} pixels"
        )
