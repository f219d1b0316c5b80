"""OpenCV's refusals reach users in our words (calib.opencv_errors), not as the text of
an assertion in OpenCV's sources. The errors are OpenCV's own, raised by real calls."""

from __future__ import annotations

import numpy as np
import pytest

from calib.calibration import calibrate
from calib.errors import CalibrationError, ImageTooLargeError
from calib.targets import decode_image
from calib.targets.views import View

#: What OpenCV's texts hold that users should not have to read.
INTERNALS = ("matH0", "Size(", "CV_IO_MAX", ".cpp", "Assertion", "-215")


def test_image_points_without_a_homography_are_said_so() -> None:
    """Every image point of a view the same pixel: cv2.calibrateCamera's homography
    assertion, said as what is wrong with the views."""
    target = np.array([[i, j, 0] for i in range(4) for j in range(3)], float)
    views = [View(f"v{k}", target, np.full((12, 2), 100.0 + k)) for k in range(3)]
    with pytest.raises(CalibrationError) as caught:
        calibrate(views, (640, 480), "r2r4")
    message = str(caught.value)
    assert "do not determine a homography" in message and "repeated or collinear" in message
    assert not [s for s in INTERNALS if s in message], message


def test_an_image_over_the_decoders_limit_is_said_so() -> None:
    """A PAM header declaring 40000 x 40000 pixels: over OpenCV's decoder limit (2**30 by
    default), refused before anything is allocated."""
    pam = b"P7\nWIDTH 40000\nHEIGHT 40000\nDEPTH 1\nMAXVAL 255\nTUPLTYPE GRAYSCALE\nENDHDR\n"
    with pytest.raises(ImageTooLargeError) as caught:
        decode_image(pam + bytes(16), "huge.pam")
    message = str(caught.value)
    assert "'huge.pam'" in message and "more pixels than the decoder allows" in message
    assert not [s for s in INTERNALS if s in message], message
