"""The JSON points file and the conversion of Zhang's data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib.errors import InvalidInputError
from calib.simulate import virtual_camera
from calib.targets.pointsfile import load_points, parse_points, points_file, zhang_views


def sample_doc() -> dict:
    return {
        "image_size": [640, 480],
        "object_points": [[0, 0], [1, 0], [0, 1], [1, 1]],
        "views": [
            {"name": "a", "image_points": [[10, 10], [20, 10], [10, 20], [20, 21]]},
            {"name": "b", "image_points": [[11, 10], [21, 10], [11, 20], [21, 21]]},
        ],
    }


def test_parse_gives_planar_views() -> None:
    pf = parse_points(sample_doc())
    assert pf.image_size == (640, 480)
    assert [v.name for v in pf.views] == ["a", "b"]
    assert pf.views[0].object_points.shape == (4, 3)
    assert np.all(pf.views[0].object_points[:, 2] == 0)
    assert pf.views[1].image_points[3].tolist() == [21.0, 21.0]


def test_round_trip_through_a_file(tmp_path) -> None:
    cam = virtual_camera(1)
    pf = points_file(
        cam.image_size, cam.object_points, [(v.name, v.image_points) for v in cam.views()]
    )
    path = tmp_path / "points.json"
    pf.save(path)
    back = load_points(path)
    assert back.image_size == cam.image_size
    for a, b in zip(back.views, pf.views, strict=True):
        assert a.name == b.name
        np.testing.assert_array_equal(a.image_points, b.image_points)


def test_accepts_bytes() -> None:
    pf = parse_points(json.dumps(sample_doc()).encode(), "upload.json")
    assert len(pf.views) == 2


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.pop("views"), "missing"),
        (lambda d: d.update(image_size=[640]), "image_size"),
        (lambda d: d.update(image_size=[640.5, 480]), "image_size"),
        (lambda d: d.update(image_size=[10**12, 480]), "image_size"),
        (lambda d: d.update(object_points=[]), "object_points"),
        (lambda d: d["object_points"].__setitem__(1, [1, "x"]), r"object_points\[1\]"),
        (
            lambda d: d["views"][1]["image_points"].pop(),
            r"views\[1\] \(b\).*3 points but object_points has 4",
        ),
        (lambda d: d["views"][0].pop("image_points"), r"views\[0\]"),
        (lambda d: d["views"][1].update(name="a"), "duplicate view name"),
        (lambda d: d.update(views=[]), "views"),
    ],
)
def test_rejects_malformed(mutate, message: str) -> None:
    doc = sample_doc()
    mutate(doc)
    with pytest.raises(InvalidInputError, match=message):
        parse_points(doc, "points.json")


def test_bad_file_is_named(tmp_path) -> None:
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(InvalidInputError, match=r"broken\.json.*not valid JSON"):
        load_points(path)
    with pytest.raises(InvalidInputError, match=r"nothere\.json"):
        load_points(tmp_path / "nothere.json")


@pytest.mark.realdata
def test_converts_zhang_data(shared_data) -> None:
    pf = zhang_views(shared_data / "zhang")
    assert pf.image_size == (640, 480)
    assert [v.name for v in pf.views] == ["data1", "data2", "data3", "data4", "data5"]
    assert all(v.image_points.shape == (256, 2) for v in pf.views)
    # Model.txt line 1 is "0 -0.5 0.5 -0.5 0.5 0 0 0" (PROVENANCE.md)
    assert pf.object_points[:4].tolist() == [[0, -0.5], [0.5, -0.5], [0.5, 0], [0, 0]]
    first = np.loadtxt(shared_data / "zhang" / "data1.txt")[0, :2]
    assert pf.views[0].image_points[0].tolist() == first.tolist()


coordinate = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(
    n_points=st.integers(1, 12),
    n_views=st.integers(1, 4),
    data=st.data(),
)
def test_parse_write_parse_is_identity(n_points: int, n_views: int, data) -> None:
    pair = st.lists(coordinate, min_size=2, max_size=2)
    doc = {
        "image_size": [data.draw(st.integers(1, 8000)), data.draw(st.integers(1, 8000))],
        "object_points": data.draw(st.lists(pair, min_size=n_points, max_size=n_points)),
        "views": [
            {
                "name": f"v{i}",
                "image_points": data.draw(st.lists(pair, min_size=n_points, max_size=n_points)),
            }
            for i in range(n_views)
        ],
    }
    first = parse_points(doc)
    again = parse_points(json.loads(first.to_json()))
    assert again.image_size == first.image_size
    np.testing.assert_array_equal(again.object_points, first.object_points)
    for a, b in zip(again.views, first.views, strict=True):
        assert a.name == b.name
        np.testing.assert_array_equal(a.image_points, b.image_points)


def sample_v2() -> dict:
    return {
        "format": 2,
        "image_size": [640, 480],
        "object_points": [[0, 0], [1, 0], [0, 1], [1, 1], [2, 2]],
        "views": [
            {"name": "a", "image_points": [[10, 10], [20, 10], [10, 20]], "ids": [0, 1, 2]},
            {
                "name": "b",
                "image_points": [[11, 10], [21, 10], [11, 20], [21, 21]],
                "object_points": [[5, 5], [6, 5], [5, 6], [6, 6]],
            },
            {"name": "c", "image_points": [[30, 30], [12, 12]], "ids": [4, 3]},
        ],
    }


def test_format_2_views_see_part_of_the_target() -> None:
    pf = parse_points(sample_v2())
    a, b, c = pf.views
    assert a.object_points.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    assert b.object_points[0].tolist() == [5.0, 5.0, 0.0] and len(b.image_points) == 4
    assert c.object_points.tolist() == [[2, 2, 0], [1, 1, 0]]
    assert pf.ids is not None and pf.ids[1] is None and pf.ids[2].tolist() == [4, 3]


def test_format_2_round_trip_keeps_ids_and_own_points(tmp_path) -> None:
    pf = parse_points(sample_v2())
    path = tmp_path / "partial.json"
    pf.save(path)
    data = json.loads(path.read_text())
    assert data["format"] == 2
    assert "ids" in data["views"][0] and "object_points" in data["views"][1]
    back = load_points(path)
    for x, y in zip(back.views, pf.views, strict=True):
        np.testing.assert_array_equal(x.object_points, y.object_points)
        np.testing.assert_array_equal(x.image_points, y.image_points)


def test_points_file_with_ids_of_a_partial_view() -> None:
    obj = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=float)
    pf = points_file((64, 48), obj, [("full", obj * 10), ("part", obj[[1, 3]] * 10, [1, 3])])
    assert pf.views[1].object_points.tolist() == [[1, 0, 0], [1, 1, 0]]
    assert parse_points(pf.to_json()).views[1].object_points.tolist() == [[1, 0, 0], [1, 1, 0]]


def test_format_1_still_reads_and_a_unknown_format_is_refused() -> None:
    assert len(parse_points(sample_doc()).views) == 2  # no "format": format 1
    assert len(parse_points({**sample_doc(), "format": 1}).views) == 2
    with pytest.raises(InvalidInputError, match="format must be one of"):
        parse_points({**sample_doc(), "format": 3})


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["views"][0].pop("ids"), r"views\[0\] \(a\): a format 2 view needs"),
        (lambda d: d["views"][0].update(ids=[0, 1]), "ids must be 3 integers"),
        (lambda d: d["views"][0].update(ids=[0, 1, 9]), r"ids must lie in 0\.\.4"),
        (lambda d: d["views"][0].update(ids=[0, 1, 1]), "must not repeat"),
        (lambda d: d["views"][0].update(ids=[0, 1, True]), "ids must be 3 integers"),
        (lambda d: d["views"][1]["object_points"].pop(), "3 object_points but 4 image_points"),
        (lambda d: d["views"][1].update(ids=[0, 1, 2, 3]), "not both"),
        (lambda d: d.pop("object_points"), "ids need the top-level object_points"),
    ],
)
def test_format_2_rejects_malformed(mutate, message: str) -> None:
    doc = sample_v2()
    mutate(doc)
    with pytest.raises(InvalidInputError, match=message):
        parse_points(doc, "partial.json")
