"""The library's exceptions.

Every error the library raises on bad input is one of these; each subclasses
the builtin that fits (``ValueError`` for bad values, ``RuntimeError`` for a
computation that could not be completed) and its message names the offending
value, so callers (the CLI, the service) can show it unchanged.
"""

from __future__ import annotations


class CalibError(Exception):
    """Base class of every error raised by :mod:`calib`."""


class UnknownModelError(CalibError, ValueError):
    """A lens-model id that is not in :data:`calib.models.MODELS`."""


class InvalidParameterError(CalibError, ValueError):
    """Missing, unexpected or non-finite model parameters or options."""


class ShapeError(CalibError, ValueError):
    """An array argument of the wrong shape or dtype."""


class InvalidInputError(CalibError, ValueError):
    """Input data that cannot be used (unreadable image, bad points file, ...)."""


class InputTooLargeError(InvalidInputError):
    """Input over a size bound (bytes, numbers, points): the service answers 413."""


class ImageTooLargeError(InputTooLargeError):
    """An image larger than the decoder allows (OpenCV's ``CV_IO_MAX_IMAGE_PIXELS``)."""


class CalibrationError(CalibError, RuntimeError):
    """A calibration that could not produce a trustworthy result."""


class PlaneError(InvalidInputError):
    """A view that cannot give the pose of a measurement plane (:mod:`calib.planes`).

    Attributes:
        reason: why, one of :data:`PLANE_ERROR_REASONS`.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


#: The reasons of :class:`PlaneError`: fewer points than a pose needs, points on a line
#: (or spread over too little of the target or the image), a view whose reprojection RMS
#: is over the threshold, target points behind the camera or beyond the lens's valid
#: field, and a refinement that did not converge.
PLANE_ERROR_REASONS = (
    "too_few_points",
    "degenerate",
    "rms_too_high",
    "behind_camera",
    "outside_lens",
    "not_converged",
)
