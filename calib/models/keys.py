"""The model-key grammar: the one place that says what ``--model`` / ``model=`` accepts.

A model key is one of

* ``all``: fit every model of :data:`ALL_FITS` and compare them (model.md section 6);
* ``auto``: the same comparison, its choice being the GAIC winner among usable
  models with a closed-form inverse (the angular ones only on a wide lens,
  :func:`calib.calibration.calibrate.calibrate`);
* a model id of the registry :data:`calib.models.MODELS` (``r2r4``, ``piecewise``...);
* ``ID-K`` for a model with segments (``piecewise-3``: K = 3 segments,
  ``piecewise-theta-4``), ``1 <= K <=`` the model's own bound
  (:data:`calib.models.piecewise.MAX_SEGMENTS`); without ``-K`` the model's own
  default (2 for ``piecewise``, 3 for ``piecewise-theta``).

The CLI, the HTTP API and the web form all call :func:`parse_model_key`; a bad
key is refused with an :class:`~calib.errors.UnknownModelError` or
:class:`~calib.errors.InvalidParameterError` naming it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from calib.errors import InvalidParameterError, UnknownModelError
from calib.models import MODELS, model_class
from calib.models.piecewise import MAX_SEGMENTS as PIECEWISE_MAX_SEGMENTS
from calib.models.piecewise import Piecewise

#: Keys that compare models instead of fitting one.
COMPARISONS = ("all", "auto")
#: The fits of ``model="all"``: key -> (model id, options other than r2 and theta2,
#: which the fit takes from its data).
ALL_FITS: dict[str, tuple[str, dict[str, int]]] = {
    "r2r4": ("r2r4", {}),
    "r1r2": ("r1r2", {}),
    "piecewise": ("piecewise", {"segments": 2}),
    "piecewise-3": ("piecewise", {"segments": 3}),
    "piecewise-4": ("piecewise", {"segments": 4}),
    "opencv5": ("opencv5", {}),
    "piecewise-theta": ("piecewise-theta", {"segments": 3}),
    "kannala-brandt": ("kannala-brandt", {}),
}
#: The model key of a calibration that names none (the CLI, the HTTP API, the client).
DEFAULT_MODEL = "piecewise"
#: Segments of ``piecewise`` given without ``-K`` (the CLI's and the API's ``segments``
#: default; with it, a model of its own default, such as ``piecewise-theta``, takes that).
DEFAULT_SEGMENTS = Piecewise.default_segments or 2
#: Most segments of any model key (the piecewise model's own bound).
MAX_SEGMENTS = PIECEWISE_MAX_SEGMENTS
#: Longest key accepted (longer text is refused before any parsing).
MAX_KEY_LENGTH = 32
_KEY = re.compile(r"([a-z][a-z0-9]*(?:-[a-z][a-z0-9]*)*)(?:-(\d{1,6}))?", re.ASCII)


@dataclass(frozen=True)
class FitSpec:
    """One fit: the registry id and its options (other than r2)."""

    model_id: str
    options: dict[str, int]

    @property
    def key(self) -> str:
        """The canonical key (``piecewise`` for 2 segments, ``piecewise-3`` for 3)."""
        k = self.options.get("segments")
        default = MODELS[self.model_id].default_segments
        return self.model_id if k is None or k == default else f"{self.model_id}-{k}"


def parse_model_key(key: Any, segments: int | None = None) -> str | FitSpec:
    """Parse and validate a model key.

    Args:
        key: ``"all"``, ``"auto"``, a registry id or ``"ID-K"``.
        segments: K for a model with segments given without ``-K`` (default 2);
            refused with a key that names K itself when the two disagree.

    Returns:
        The comparison key (``"all"`` / ``"auto"``) or the :class:`FitSpec`.

    Raises:
        UnknownModelError: not a registered model.
        InvalidParameterError: malformed key, a segment count on a model
            without segments, or K outside the model's bound.

    Example:
        >>> parse_model_key("piecewise-3")
        FitSpec(model_id='piecewise', options={'segments': 3})
        >>> parse_model_key("auto")
        'auto'
    """
    if not isinstance(key, str) or not key or len(key) > MAX_KEY_LENGTH:
        raise InvalidParameterError(
            f"model must be a key of at most {MAX_KEY_LENGTH} characters, got {key!r}"
        )
    if key in COMPARISONS:
        return key
    match = _KEY.fullmatch(key)
    if match is None:
        raise InvalidParameterError(
            f"malformed model key {key!r}: expected one of {', '.join(model_key_choices())} "
            f"or ID-K with 1 <= K <= {MAX_SEGMENTS} (e.g. piecewise-3)"
        )
    model_id, k_text = match.group(1), match.group(2)
    try:
        cls = model_class(model_id)
    except UnknownModelError:  # the registry knows its ids; a key may also be these
        raise UnknownModelError(
            f"unknown model {key!r}: expected one of {', '.join(model_key_choices())} "
            f"or ID-K with 1 <= K <= {MAX_SEGMENTS} (e.g. piecewise-3)"
        ) from None
    if "segments" not in cls.option_names:
        if k_text is not None or segments not in (None, DEFAULT_SEGMENTS):
            raise InvalidParameterError(f"model {model_id!r} has no segments, got {key!r}")
        return FitSpec(model_id, {})
    if k_text is not None and segments not in (None, DEFAULT_SEGMENTS, int(k_text)):
        raise InvalidParameterError(
            f"model key {key!r} and segments={segments!r} disagree; give K once"
        )
    k: Any = (
        int(k_text)
        if k_text is not None
        else (cls.default_segments if segments in (None, DEFAULT_SEGMENTS) else segments)
    )
    if isinstance(k, bool) or not isinstance(k, int):
        raise InvalidParameterError(f"segments must be an integer, got {k!r}")
    cls(None, segments=k, **{str(cls.span_option): 1.0})  # the model validates its bound on K
    return FitSpec(model_id, {"segments": k})


def model_key_choices() -> list[str]:
    """The keys a form or a CLI lists (the default first; any ``ID-K`` is accepted too)."""
    keys = ["piecewise", *COMPARISONS, *MODELS, *ALL_FITS]
    return list(dict.fromkeys(keys))
