"""The binary maps format (``format=bin``): remap tables a C++ program reads with OpenCV alone.

One file: a 256-byte little-endian header, then ``map1``'s bytes, then ``map2``'s,
each in C order exactly as ``cv2.remap`` takes them. The header names the size, the
OpenCV type of each table, the camera matrix, the ROI, the map type, the direction,
``alpha``, the profile version and the ETag of the answer, and holds a CRC-32 of the
whole file, so a stored copy (the clients' disk caches keep the body as served) is
one self-checking file. The byte table is in docs/maps.md ("The binary maps format").

numpy, struct and zlib only: the Python client imports this module.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

MAGIC = b"UNDMAPS\0"
FORMAT_VERSION = 1
HEADER_SIZE = 256
#: The media type of the format (``Accept`` chooses it as ``format=bin`` does).
MEDIA_TYPE = "application/vnd.undistort.maps"
#: The longest ETag the header holds (the service's are 30-odd characters).
ETAG_BYTES = 64
#: Offset of the CRC-32 field; the CRC is of the whole file with this field zero.
CRC_OFFSET = 16

#: The header up to the ETag: magic, format version, header size, CRC-32, profile
#: version, width, height, map1/map2 OpenCV type, map1/map2 bytes, ROI (x, y, w, h),
#: camera matrix (row-major), map type, direction (ASCII, NUL-padded), alpha (NaN: none).
_FIXED = struct.Struct("<8sIIIIIIiiQQ4i9d16s16sd")
_RESERVED = HEADER_SIZE - ETAG_BYTES - _FIXED.size
assert _RESERVED >= 0

#: OpenCV's type codes (CV_32FC1, CV_16SC2, CV_16UC1) of each map type's tables.
CV_32FC1, CV_16SC2, CV_16UC1 = 5, 11, 2
#: map type -> (map1 type, map1 dtype and channels), (map2 type, map2 dtype).
LAYOUTS: dict[str, tuple[tuple[int, str, int], tuple[int, str, int]]] = {
    "float32": ((CV_32FC1, "<f4", 1), (CV_32FC1, "<f4", 1)),
    "fixed16": ((CV_16SC2, "<i2", 2), (CV_16UC1, "<u2", 1)),
}


#: The byte table of the format (offset, size, type, field): docs/maps.md and openapi.yaml
#: show it as it stands here (tests/service/test_maps_format.py compares).
LAYOUT_TABLE: tuple[tuple[str, str, str, str], ...] = (
    ("0", "8", "bytes", "magic `UNDMAPS\\0`"),
    ("8", "4", "uint32", "format version, 1"),
    ("12", "4", "uint32", "header size, 256: the offset of `map1`"),
    ("16", "4", "uint32", "CRC-32 (zlib's, IEEE) of the whole file with these 4 bytes zero"),
    ("20", "4", "uint32", "profile version"),
    ("24", "4", "uint32", "width W"),
    ("28", "4", "uint32", "height H"),
    ("32", "4", "int32", "OpenCV type of `map1`: 5 `CV_32FC1` (float32), 11 `CV_16SC2` (fixed16)"),
    ("36", "4", "int32", "OpenCV type of `map2`: 5 `CV_32FC1` (float32), 2 `CV_16UC1` (fixed16)"),
    ("40", "8", "uint64", "bytes of `map1` (W·H·4)"),
    ("48", "8", "uint64", "bytes of `map2` (W·H·4 float32, W·H·2 fixed16)"),
    ("56", "16", "4 × int32", "ROI `x, y, w, h`"),
    ("72", "72", "9 × float64", "camera matrix of the corrected image, row-major"),
    ("144", "16", "ASCII, NUL-padded", "map type: `float32` or `fixed16`"),
    ("160", "16", "ASCII, NUL-padded", "direction: `undistort` or `distort`"),
    ("176", "8", "float64", "`alpha`; NaN when none was asked (the profile's camera matrix kept)"),
    ("184", "8", "—", "reserved, zero"),
    ("192", "64", "ASCII, NUL-padded", "the answer's ETag, quotes included"),
    ("256", "`map1` bytes", "table", "`map1`: float32 x (H×W) or int16 (x, y) pairs (H×W×2)"),
    (
        "256 + `map1` bytes",
        "`map2` bytes",
        "table",
        "`map2`: float32 y (H×W) or uint16 indices (H×W)",
    ),
)


def byte_table() -> str:
    """:data:`LAYOUT_TABLE` as a Markdown table."""
    rows = ["| offset | size | type | field |", "| --- | --- | --- | --- |"]
    return "\n".join(rows + [f"| {' | '.join(row)} |" for row in LAYOUT_TABLE])


class MapsFormatError(ValueError):
    """A body or cache file that is not a complete, intact maps file."""


@dataclass(frozen=True)
class MapsFile:
    """A decoded maps file: the tables and what the header says about them."""

    map1: NDArray[Any]
    map2: NDArray[Any]
    camera_matrix: NDArray[np.float64]
    roi: tuple[int, int, int, int]
    map_type: str
    direction: str
    alpha: float | None
    version: int
    etag: str


def _ascii(text: str, size: int, what: str) -> bytes:
    data = text.encode("ascii")
    if len(data) > size or b"\0" in data:
        raise ValueError(f"{what} {text!r} does not fit the {size}-byte header field")
    return data


def _bytes(table: NDArray[Any]) -> memoryview:
    """A table's bytes, little-endian in C order (no copy where the table is already so)."""
    return np.ascontiguousarray(table, dtype=table.dtype.newbyteorder("<")).data.cast("B")


def header(
    map1: NDArray[Any],
    map2: NDArray[Any],
    camera_matrix: NDArray[np.float64],
    roi: tuple[int, int, int, int],
    map_type: str,
    direction: str,
    alpha: float | None,
    version: int,
    etag: str,
) -> bytes:
    """The 256-byte header of these tables, its CRC-32 covering the tables too."""
    (type1, _, _), (type2, _, _) = LAYOUTS[map_type]
    height, width = map1.shape[:2]
    fixed = _FIXED.pack(
        MAGIC, FORMAT_VERSION, HEADER_SIZE, 0, version, width, height, type1, type2,
        map1.nbytes, map2.nbytes, *roi, *np.asarray(camera_matrix, np.float64).ravel(),
        _ascii(map_type, 16, "map type"), _ascii(direction, 16, "direction"),
        math.nan if alpha is None else float(alpha),
    )  # fmt: skip
    raw = fixed + bytes(_RESERVED) + _ascii(etag, ETAG_BYTES, "ETag").ljust(ETAG_BYTES, b"\0")
    crc = zlib.crc32(_bytes(map2), zlib.crc32(_bytes(map1), zlib.crc32(raw)))
    return raw[:CRC_OFFSET] + struct.pack("<I", crc) + raw[CRC_OFFSET + 4 :]


def parts(head: bytes, map1: NDArray[Any], map2: NDArray[Any]) -> list[memoryview]:
    """The file as three buffers (header, map1, map2), without copying the tables."""
    return [memoryview(head), _bytes(map1), _bytes(map2)]


def decode(body: bytes | memoryview) -> MapsFile:
    """The tables of a complete, intact maps file (copies, writable).

    Raises:
        MapsFormatError: not this format, another format version, torn (a size that does
            not add up) or corrupted (the CRC-32 differs).
    """
    data = memoryview(body).cast("B")
    if len(data) < HEADER_SIZE or bytes(data[:8]) != MAGIC:
        raise MapsFormatError(f"not a maps file ({len(data)} bytes, no {MAGIC!r} header)")
    fields = _FIXED.unpack_from(data)
    fmt, size, crc, version, width, height, type1, type2, n1, n2 = fields[1:11]
    if fmt != FORMAT_VERSION or size != HEADER_SIZE:
        raise MapsFormatError(
            f"maps format version {fmt} (header {size} bytes) is not {FORMAT_VERSION}"
        )
    if len(data) != size + n1 + n2:
        raise MapsFormatError(
            f"torn maps file: {len(data)} bytes, the header says {size + n1 + n2}"
        )
    zeroed = bytes(data[:CRC_OFFSET]) + bytes(4) + bytes(data[CRC_OFFSET + 4 : size])
    if zlib.crc32(data[size:], zlib.crc32(zeroed)) != crc:
        raise MapsFormatError("corrupted maps file: its CRC-32 does not match")
    roi, matrix = fields[11:15], fields[15:24]
    map_type, direction = (f.rstrip(b"\0").decode("ascii") for f in fields[24:26])
    alpha = fields[26]
    if map_type not in LAYOUTS:
        raise MapsFormatError(f"unknown map type {map_type!r}")
    (want1, dtype1, ch1), (want2, dtype2, _) = LAYOUTS[map_type]
    sizes = [width * height * ch * np.dtype(dt).itemsize for _, dt, ch in LAYOUTS[map_type]]
    if (type1, type2) != (want1, want2) or [n1, n2] != sizes:
        raise MapsFormatError(f"table types {type1}, {type2} or sizes do not fit {map_type}")
    shape1 = (height, width, ch1) if ch1 > 1 else (height, width)
    map1 = np.frombuffer(data[size : size + n1], dtype1).reshape(shape1).astype(dtype1[1:])
    map2 = np.frombuffer(data[size + n1 :], dtype2).reshape(height, width).astype(dtype2[1:])
    etag = bytes(data[HEADER_SIZE - ETAG_BYTES : HEADER_SIZE]).rstrip(b"\0").decode("ascii")
    return MapsFile(
        map1, map2, np.array(matrix, np.float64).reshape(3, 3),
        (roi[0], roi[1], roi[2], roi[3]), map_type, direction,
        None if math.isnan(alpha) else float(alpha), version, etag,
    )  # fmt: skip
