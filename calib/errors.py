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
