"""Tests of calib.models.keys: the one model-key grammar of the CLI, the API and the web form."""

from __future__ import annotations

import pytest

from calib.errors import InvalidParameterError, UnknownModelError
from calib.models import MODELS
from calib.models.keys import ALL_FITS, FitSpec, model_key_choices, parse_model_key
from calib.models.piecewise import MAX_SEGMENTS


def test_every_listed_key_parses_and_round_trips() -> None:
    for key in model_key_choices():
        spec = parse_model_key(key)
        assert spec == key if key in ("all", "auto") else isinstance(spec, FitSpec)
        if isinstance(spec, FitSpec):
            assert spec.key == key
    assert set(MODELS) | set(ALL_FITS) | {"all", "auto"} == set(model_key_choices())


def test_segments_from_the_key_or_the_argument() -> None:
    assert parse_model_key("piecewise-3") == FitSpec("piecewise", {"segments": 3})
    assert parse_model_key("piecewise", 5) == FitSpec("piecewise", {"segments": 5})
    assert parse_model_key("piecewise") == FitSpec("piecewise", {"segments": 2})
    assert parse_model_key(f"piecewise-{MAX_SEGMENTS}").options["segments"] == MAX_SEGMENTS
    with pytest.raises(InvalidParameterError, match="disagree"):
        parse_model_key("piecewise-3", 4)


@pytest.mark.parametrize(
    ("key", "error", "match"),
    [
        ("piecewise-99999", InvalidParameterError, rf"\[1, {MAX_SEGMENTS}\]"),
        ("piecewise-0", InvalidParameterError, "segments"),
        ("piecewise-9999999999", InvalidParameterError, "malformed"),
        ("r2r4-3", InvalidParameterError, "no segments"),
        ("fisheye", UnknownModelError, "unknown model"),
        ("Piecewise", InvalidParameterError, "malformed"),
        ("piecewise-", InvalidParameterError, "malformed"),
        ("", InvalidParameterError, "at most"),
        ("x" * 40, InvalidParameterError, "at most"),
    ],
)
def test_bad_keys_are_refused_with_their_reason(key: str, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        parse_model_key(key)


def test_an_unknown_model_lists_every_key_the_grammar_accepts() -> None:
    """The message names every key a user can type: the comparisons, each registry id and
    the ID-K form with its bound (not only the registry's ids)."""
    with pytest.raises(UnknownModelError) as info:
        parse_model_key("fisheye")
    text = str(info.value)
    for key in ["all", "auto", *MODELS, *ALL_FITS]:
        assert key in text
    assert "ID-K" in text and str(MAX_SEGMENTS) in text


def test_segments_on_a_model_without_them_is_refused() -> None:
    with pytest.raises(InvalidParameterError, match="no segments"):
        parse_model_key("r1r2", 3)
