"""Fuzzing the readers of documents from outside (issue 23): profiles in JSON, OpenCV and
ROS YAML, and points files, fed big, nested, aliased and out-of-range values.

Every document either reads or is refused with one of the library's input errors
(:class:`calib.errors.CalibError`, never a ``CalibrationError``), each in bounded time:
hypothesis's deadline fails an example that takes more than a second.
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from calib.camera import parse_pair
from calib.errors import CalibError, CalibrationError, InvalidInputError
from calib.jsonread import load_json, shown
from calib.models.keys import parse_model_key
from calib.profiles import Profile, read_profile, to_opencv_yaml, to_ros_yaml
from calib.targets.pointsfile import parse_points
from tests.support import boards

FUZZ = settings(
    max_examples=60, deadline=1000, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)

#: Numbers of every kind a document may carry: huge and tiny, integers of many digits.
NUMBERS = st.one_of(
    st.integers(-(10**30), 10**30),
    st.sampled_from([2**53, 2**53 + 1, 2**63, 2**70, 10**400, -(10**4000)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 5e-324, 0.0, -0.0]),
)
LEAVES = st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=20))
VALUES = st.recursive(
    LEAVES,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=30,
)


def _fitted() -> dict[str, Any]:
    return boards.fitted_profile().to_dict()


def _paths(value: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a value inside ``value`` (dict keys and list indices)."""
    out = [prefix]
    if isinstance(value, dict):
        for k, v in value.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for k, v in enumerate(value[:4]):
            out += _paths(v, (*prefix, k))
    return out


def _replaced(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    doc = json.loads(json.dumps(doc))
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return doc


def _refused_or_read(read: Any, text: str | bytes) -> None:
    try:
        read(text)
    except CalibrationError:  # pragma: no cover - the failure this test looks for
        raise
    except CalibError as exc:
        assert len(str(exc)) < 1000, "an error message must not carry a whole value"


def _points_doc() -> dict[str, Any]:
    cam = boards.camera()
    obj = cam.object_points[:, :2].tolist()
    views = [
        {"name": f"v{k}", "image_points": v.image_points.tolist(), "ids": list(range(len(obj)))}
        for k, v in enumerate(cam.views(0.0)[:2])
    ]
    return {"format": 2, "image_size": list(cam.image_size), "object_points": obj, "views": views}


@pytest.fixture(scope="module")
def documents() -> dict[str, tuple[Any, list[tuple[Any, ...]]]]:
    """Each reader's valid document and every path inside it."""
    docs = {"profile": _fitted(), "points": _points_doc()}
    return {name: (doc, _paths(doc)) for name, doc in docs.items()}


READERS = {
    "profile": lambda t: read_profile(t, "json"),
    "points": lambda t: parse_points(t, "points", max_points=500, max_views=10),
}


@FUZZ
@given(data=st.data(), value=VALUES, reader=st.sampled_from(sorted(READERS)))
def test_a_document_with_any_value_anywhere_reads_or_is_refused(
    documents: dict[str, tuple[Any, list[tuple[Any, ...]]]],
    data: st.DataObject,
    value: Any,
    reader: str,
) -> None:
    doc, paths = documents[reader]
    text = json.dumps(_replaced(doc, data.draw(st.sampled_from(paths)), value))
    _refused_or_read(READERS[reader], text)


@FUZZ
@given(depth=st.integers(1, 200_000), opener=st.sampled_from(["[", '{"a":']))
def test_nesting_is_refused_not_crashed(depth: int, opener: str) -> None:
    _refused_or_read(lambda t: read_profile(t, "json"), opener * depth)
    _refused_or_read(parse_points, opener * depth)


def _yaml_leaf(value: Any) -> str:
    if isinstance(value, float) and value != value:
        return ".nan"
    return json.dumps(value)


@FUZZ
@given(
    value=st.one_of(NUMBERS, st.text(max_size=10)),
    key=st.sampled_from(["image_width", "rows", "data", "k1"]),
    levels=st.integers(0, 8),
    fmt=st.sampled_from(["ros-yaml", "opencv-yaml"]),
)
def test_yaml_with_big_numbers_and_aliases_reads_or_is_refused(
    value: Any, key: str, levels: int, fmt: str
) -> None:
    profile = Profile.from_dict(_fitted())
    text = to_ros_yaml(profile) if fmt == "ros-yaml" else to_opencv_yaml(profile)
    leaf = _yaml_leaf(value)
    text = text.replace(f"{key}: ", f"{key}: {leaf} #", 1) if f"{key}: " in text else text
    if levels:  # an alias bomb of `levels` levels, each nine of the one before
        lines = ["l0: &l0 [x, x, x, x, x, x, x, x, x]"]
        lines += [f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, levels + 1)]
        text += "\n".join(lines) + "\n"
    _refused_or_read(lambda t: read_profile(t, fmt), text)


@FUZZ
@given(count=st.integers(0, 300_000))
def test_a_points_file_is_counted_while_it_is_parsed(count: int) -> None:
    text = '{"views": [{"image_points": [' + ", ".join(["[1, 2]"] * count) + "]}]}"
    _refused_or_read(lambda t: parse_points(t, "points", max_points=1000), text)


def test_numbers_out_of_bounds_are_named_by_their_field() -> None:
    for literal in ("1e400", "NaN", "-Infinity", str(2**53 + 1), "9" * 5000):
        with pytest.raises(CalibError, match=r"a\.b\[1\]\[0\] is"):
            load_json(f'{{"a": {{"b": [1, [{literal}]]}}}}', "doc")
    assert load_json('{"a": [9007199254740992, 1.5e300]}', "doc") == {"a": [2**53, 1.5e300]}


def test_shown_is_bounded_whatever_the_value() -> None:
    big: list[Any] = []
    for _ in range(1000):
        big = [big, "x" * 10**5]
    assert len(shown(big)) <= 80 and len(shown("y" * 10**7, 200)) <= 200


def test_grammar_fields_take_ascii_digits_only() -> None:
    assert parse_pair("9x6") == (9, 6) and parse_model_key("piecewise-3").options == {"segments": 3}
    for text in ("\u0669x\u0666", "\uff19x6", "9x\u0666"):
        with pytest.raises(InvalidInputError, match="must look like"):
            parse_pair(text)
    with pytest.raises(CalibError):
        parse_model_key("piecewise-\u0663")
