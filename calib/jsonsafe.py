"""Strict JSON for the library's documents: NaN and infinity (which JSON lacks) become null.

One rule for every document written (profiles, results, detections, the
service's job records, the command's JSON output): a non-finite float is
``None``, numpy scalars and arrays become Python numbers and lists.
"""

from __future__ import annotations

import math
import numbers
from typing import Any


def finite_or_none(value: object) -> float | None:
    """``value`` as a float if it is a finite real number (not a bool), else None (JSON's null).

    The one rule for "a finite number or nothing": numpy scalars count, an integer too
    large for a float does not.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def json_safe(value: Any) -> Any:
    """A JSON-ready copy of ``value``: dicts (str keys), lists, numbers, strings, None.

    numpy scalars and arrays become Python values (``tolist``); non-finite floats None.
    """
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist"):
        return json_safe(value.tolist())
    if isinstance(value, float):
        return finite_or_none(value)
    return value
