"""Reading JSON from outside: every number bounded before it is converted.

Python's ``json`` turns ``1e400`` into infinity, an integer of 10**400 into an integer
no float holds, and refuses one of more than 4300 digits with a bare ``ValueError``.
:func:`load_json` reads each number's text first: an integer has at most
:data:`MAX_INT_DIGITS` digits and lies within ``±2**53`` (the integers JSON
readers agree on), a float is finite, and ``NaN``/``Infinity`` are refused; the
error names the field (``views[0].image_points[3][1]``). ``max_numbers`` counts
the numbers while the text is parsed, so a huge document stops early.

:func:`shown` is the one bounded rendering of a user's value in a message.
"""

from __future__ import annotations

import json
import math
import reprlib
from typing import Any

from calib.errors import InputTooLargeError, InvalidInputError

#: The most digits of an integer's text (2**53 has 16).
MAX_INT_DIGITS = 20

#: The longest text of one float (Python's repr of a double needs at most 24 characters).
MAX_FLOAT_CHARS = 64

#: The integers every JSON reader holds exactly.
MAX_JSON_INT = 2**53

_SHOWN = reprlib.Repr()
_SHOWN.maxstring = 60
_SHOWN.maxother = 60
_SHOWN.maxlist = _SHOWN.maxtuple = _SHOWN.maxdict = 6
_SHOWN.maxlevel = 3


def shown(value: object, limit: int = 80) -> str:
    """A bounded repr of ``value`` for an error message (never the whole of a big value).

    Example:
        >>> shown(list(range(100)))
        '[0, 1, 2, 3, 4, 5, ...]'
    """
    text = _SHOWN.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Refused:
    """A number's text that is out of bounds, kept where it stood so its field can be named."""

    __slots__ = ("text",)

    def __init__(self, text: str) -> None:
        self.text = text


def _path(parts: list[str | int]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "the document"


def _first_refused(value: Any) -> tuple[str, _Refused] | None:
    """The path and number of the first refused number, depth first (no recursion)."""
    stack: list[tuple[list[str | int], Any]] = [([], value)]
    while stack:
        parts, item = stack.pop()
        if isinstance(item, _Refused):
            return _path(parts), item
        if isinstance(item, dict):
            children = [([*parts, shown(k, 40)[1:-1]], v) for k, v in item.items()]
        elif isinstance(item, list):
            children = [([*parts, k], v) for k, v in enumerate(item)]
        else:
            continue
        stack.extend(reversed(children))
    return None


def load_json(text: str | bytes, source: str, max_numbers: int | None = None) -> Any:
    """Parse JSON from outside with every number bounded (see the module docstring).

    Args:
        text: the document (UTF-8 bytes or text).
        source: what it is, for the messages ("points file", "profile").
        max_numbers: the most numbers it may hold (None: no bound); counted while parsing.

    Raises:
        InvalidInputError: not JSON, nested too deeply, or a number out of bounds (naming
            its field).
        InputTooLargeError: more than ``max_numbers`` numbers.
    """
    count = 0
    refused = False
    most = math.inf if max_numbers is None else max_numbers

    def refuse(s: str) -> _Refused:
        nonlocal refused
        refused = True
        return _Refused(s)

    def integer(s: str) -> int | _Refused:
        nonlocal count
        count += 1
        if count > most:
            raise InputTooLargeError(f"{source} holds more than {max_numbers} numbers")
        if len(s) > MAX_INT_DIGITS + 1:
            return refuse(s)
        value = int(s)
        return value if -MAX_JSON_INT <= value <= MAX_JSON_INT else refuse(s)

    def real(s: str) -> float | _Refused:
        nonlocal count
        count += 1
        if count > most:
            raise InputTooLargeError(f"{source} holds more than {max_numbers} numbers")
        value = float(s) if len(s) <= MAX_FLOAT_CHARS else math.inf
        return value if value - value == 0.0 else refuse(s)  # inf - inf and nan are nan

    try:
        data = json.loads(text, parse_int=integer, parse_float=real, parse_constant=refuse)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"{source} is not valid JSON: {shown(str(exc), 200)}") from exc
    except RecursionError as exc:
        raise InvalidInputError(f"{source} is nested too deeply") from exc
    found = _first_refused(data) if refused else None  # the walk only to name the field
    if found is not None:
        where, number = found
        raise InvalidInputError(
            f"{source}: {where} is {shown(number.text, 40)}: numbers must be finite, integers "
            f"within ±2**53 (at most {MAX_INT_DIGITS} digits)"
        )
    return data
