"""OpenCV's refusals said in our words: what is wrong with the input.

Not where in OpenCV's sources an assertion failed.

The one place that turns a ``cv2.error`` into a message for users (the library's
errors, the service's answers); the full OpenCV text goes to the logs only.
"""

from __future__ import annotations

import cv2

#: Fragments of OpenCV's assertion texts and what they mean for our inputs.
_KNOWN = (
    (
        "matH0.size() == Size(3, 3)",
        "a view's image points do not determine a homography with its target points "
        "(they are repeated or collinear in the image)",
    ),
    ("nimages > 0", "no views"),
    ("ni >= 0", "a view has no points"),
    ("ni == ni1", "a view has different numbers of target and image points"),
    ("Unexpected end of input stream", "the data ends early (a cut file)"),
)


#: What a refusal by an OpenCV function means for our inputs, where it is known.
_BY_FUNCTION = {
    "validateInputImageSize": "the image declares more pixels than the decoder allows",
}


def meaning(func: str, text: str) -> str:
    """Our words for a refusal by OpenCV's function ``func`` whose message is ``text``."""
    for fragment, words in _KNOWN:
        if fragment in text:
            return words
    if func in _BY_FUNCTION:
        return _BY_FUNCTION[func]
    return f"OpenCV's {func} refused the input" if func else "OpenCV refused the input"


def describe(exc: cv2.error) -> str:
    """What ``exc`` says about the input, without OpenCV's source locations and checks."""
    func = str(getattr(exc, "func", "") or "").strip()
    return meaning(func, str(getattr(exc, "err", "") or exc))
