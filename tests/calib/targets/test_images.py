"""Image decoding and the image digest of the duplicate-image check (calib.targets.images)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.errors import InvalidInputError
from calib.targets.images import decode_image, image_digest


def _picture() -> np.ndarray:
    return np.random.default_rng(3).integers(0, 256, (48, 64), dtype=np.uint8)


def test_a_picture_has_one_digest_in_any_lossless_encoding_and_as_bgr() -> None:
    gray = _picture()
    encodings = [
        cv2.imencode(".png", gray, [cv2.IMWRITE_PNG_COMPRESSION, 0])[1].tobytes(),
        cv2.imencode(".png", gray, [cv2.IMWRITE_PNG_COMPRESSION, 9])[1].tobytes(),
        cv2.imencode(".bmp", gray)[1].tobytes(),
    ]
    assert len(set(encodings)) == 3  # different files
    digests = {image_digest(decode_image(data, "x")) for data in encodings}
    # a BGR array whose channels are equal converts to the same gray pixels
    digests.add(image_digest(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)))
    assert digests == {image_digest(gray)}


def test_other_pixels_or_another_shape_give_another_digest() -> None:
    gray = _picture()
    changed = gray.copy()
    changed[10, 10] ^= 1
    # the same bytes in another shape are another picture
    reshaped = np.ascontiguousarray(gray.reshape(64, 48))
    assert len({image_digest(gray), image_digest(changed), image_digest(reshaped)}) == 3


def test_rejects_what_is_not_an_image() -> None:
    with pytest.raises(InvalidInputError, match="must be"):
        image_digest(np.zeros((2, 2, 2, 2), np.uint8))


def test_a_size_mismatch_names_the_odd_image_not_every_image() -> None:
    """Nine images of one size and one of another: the message gives the common size and
    the one image that differs (issue 22 saw every image listed)."""
    from calib.targets.images import common_image_size

    sizes = [(f"left{i:02d}.jpg", (640, 480)) for i in range(1, 10)]
    with pytest.raises(InvalidInputError) as info:
        common_image_size([*sizes[:4], ("odd.jpg", (1280, 960)), *sizes[4:]])
    text = str(info.value)
    assert "9 of 10 are 640x480" in text and "odd.jpg is 1280x960" in text
    assert "left01.jpg" not in text
    assert common_image_size(sizes) == (640, 480)
