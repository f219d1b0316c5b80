"""What a write token imports is untrusted (issue 23), on a real ``undistort serve``
whose every process has a 2.5 GiB address space (``RLIMIT_AS``): a request that would
take gigabytes fails there, as a 500 or a dead server, instead of taking the machine down.

Profiles are checked at the door (PUT), and one stored before the checks existed
(written into the store directly) is served with a warning, never a 500; YAML has no
anchors or aliases; every number of an imported document or points file is bounded
before it is converted; points files are bounded by bytes before they are parsed and
counted while they are.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterator
from contextlib import closing
from typing import Any

import httpx
import numpy as np
import pytest

from service.api.params import warning_headers
from service.store import Store
from tests.support import boards
from tests.support.hardening import json_error
from tests.support.server import Server, serving

#: Each server process's address space: about 1.2 GiB at rest, so a request has ~1.3 GiB.
ADDRESS_SPACE = 5 * 2**29

#: A points file's byte bound in this module (the default is 64 MiB).
POINTS_FILE_BYTES = 200_000

CAM = "untrusted"


def _fitted() -> dict[str, Any]:
    """A profile calibrated from noisy exact points of the boards' camera (has a covariance)."""
    return boards.fitted_profile().to_dict()


def _doc(**changes: Any) -> dict[str, Any]:
    doc = copy.deepcopy(_fitted())
    for path, value in changes.items():
        *parents, last = path.split("__")
        node = doc
        for p in parents:
            node = node[p]
        node[last] = value
    return doc


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> str:
    return f"sqlite:///{tmp_path_factory.mktemp('untrusted-db') / 'store.sqlite3'}"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory, db: str) -> Iterator[Server]:
    env = {
        "UNDISTORT_DATABASE_URL": db,
        "UNDISTORT_MAX_POINTS_FILE_BYTES": str(POINTS_FILE_BYTES),
        "UNDISTORT_MAX_POINTS": "3000",
    }
    with serving(tmp_path_factory.mktemp("untrusted"), env, address_space=ADDRESS_SPACE) as s:
        with s.client() as http:
            assert http.post("/cameras", json={"id": CAM}).status_code == 201
            r = http.put(f"/cameras/{CAM}/profile", content=json.dumps(_fitted()))
            assert r.status_code == 201, r.text
        yield s


@pytest.fixture
def http(server: Server) -> Iterator[httpx.Client]:
    with server.client() as client:
        yield client


def _put(http: httpx.Client, doc: Any, camera: str = CAM) -> httpx.Response:
    body = doc if isinstance(doc, str | bytes) else json.dumps(doc)
    return http.put(f"/cameras/{camera}/profile", content=body)


def _store_raw(db: str, camera: str, document: str) -> None:
    """Store a document as a version without the import's checks (as before they existed)."""
    with closing(Store(db)) as store:
        store.add_profile_version(camera, document, "import")


# -- one check at the door ------------------------------------------------------------------

_W, _H = 640, 480


def _ring(n: int) -> list[list[float]]:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([320 + 200 * np.cos(t), 240 + 200 * np.sin(t)], axis=1).tolist()


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"covariance__coverage": _ring(20_000)}, "coverage must be a polygon of 3 to 64"),
        ({"covariance__coverage": [[320, 240]] * 80_000}, "coverage must be a polygon"),
        ({"covariance__coverage": [[0, 0], [1e5, 0], [0, 1e5]]}, "coverage reaches outside"),
        ({"intrinsics__gamma": 1e308}, "skew"),
        ({"covariance__sigma_px": True}, "sigma_px"),
        ({"covariance__sigma_px": 1e9}, "sigma_px"),
        ({"covariance__parameters": ["alpha", "gamma", "beta", "u0", "v0", "k1", "k3"]}, "k2"),
        ({"covariance__matrix": (-np.eye(7)).tolist()}, "positive semi-definite"),
        ({"covariance__matrix": (1e300 * np.eye(7)).tolist()}, "standard deviation"),
    ],
)
def test_implausible_imports_are_422(
    http: httpx.Client, changes: dict[str, Any], named: str
) -> None:
    detail = json_error(_put(http, _doc(**changes)), 422, "invalid_input")
    assert named in detail and len(detail) < 500


def test_an_import_keeps_no_verdict_and_says_so(http: httpx.Client) -> None:
    camera = "claims-a-verdict"
    assert http.post("/cameras", json={"id": camera}).status_code == 201
    claimed = {"rms": 0.01, "verdict": {"status": "pass", "reasons": []}}
    r = _put(http, _doc(quality=claimed), camera)
    assert r.status_code == 201, r.text
    assert any("no verdict of ours" in w for w in r.json()["warnings"])
    stored = http.get(f"/cameras/{camera}/profile").json()
    assert stored["quality"] == {} and stored["covariance"] == _fitted()["covariance"]
    # without its claims it is the profile the plain document holds: the same version
    again = _put(http, _doc(), camera)
    assert (again.status_code, again.json()["version"]) == (200, r.json()["version"]), again.text


# -- numbers bounded before any conversion --------------------------------------------------


#: A number no document holds, replaced by each literal in the text.
_SENTINEL = 123456.789


@pytest.mark.parametrize(
    ("field", "literal"),
    [
        ("intrinsics.alpha", "1" + "0" * 400),
        ("params.k1", "1e400"),
        ("options.r2", "-" + "7" * 4400),
        ("covariance.matrix[0][0]", "9" * 5000),
        ("quality.rms", "NaN"),
    ],
)
def test_out_of_range_numbers_in_a_profile_are_422_naming_the_field(
    http: httpx.Client, field: str, literal: str
) -> None:
    doc = _doc()
    if field.startswith("covariance"):
        doc["covariance"]["matrix"][0][0] = _SENTINEL
    else:
        parent, key = field.split(".")
        doc.setdefault(parent, {})[key] = _SENTINEL
    text = json.dumps(doc).replace(repr(_SENTINEL), literal)
    detail = json_error(_put(http, text), 422, "invalid_input")
    assert field in detail and len(detail) < 300


def test_yaml_aliases_are_refused_unexpanded(http: httpx.Client) -> None:
    bomb = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    for k in range(1, 9):
        refs = ", ".join([f"*{chr(96 + k)}"] * 9)
        bomb.append(f"{chr(97 + k)}: &{chr(97 + k)} [{refs}]")
    ros = "\n".join(["distortion_model: plumb_bob", *bomb]) + "\n"
    detail = json_error(_put(http, ros), 422, "invalid_input")
    assert "anchors and aliases" in detail and len(detail) < 300
    opencv = "%YAML:1.0\n---\nimage_width: &w 640\nimage_height: *w\n"
    detail = json_error(_put(http, opencv), 422, "invalid_input")
    assert "anchors and aliases" in detail
    digits = "distortion_model: plumb_bob\nimage_width: " + "9" * 5000 + "\n"
    detail = json_error(_put(http, digits), 422, "invalid_input")
    assert "more than 20 digits" in detail


# -- a stored profile that fails the checks is served, with a warning -----------------------


@pytest.fixture(scope="module")
def stored_bad(server: Server, db: str) -> str:
    """A camera whose versions 2.. were stored without the checks: a coverage of 20 000
    vertices, then quality figures no page can show (the active one)."""
    camera = "stored-bad"
    with server.client() as http:
        assert http.post("/cameras", json={"id": camera}).status_code == 201
        assert _put(http, _doc(), camera).status_code == 201
    _store_raw(db, camera, json.dumps(_doc(covariance__coverage=_ring(20_000))))
    quality = {"rms": 10**400, "verdict": "pass", "fit": {"a": 1}}
    _store_raw(db, camera, json.dumps(_doc(quality=quality)))
    return camera


def test_a_stored_profile_failing_the_checks_is_served_with_warnings(
    http: httpx.Client, stored_bad: str
) -> None:
    base = f"/cameras/{stored_bad}"
    r = http.get(f"{base}/uncertainty", params={"version": 2, "grid": "256x256"})
    detail = json_error(r, 422, "invalid_input")
    assert "no usable parameter covariance" in detail and "coverage must be a polygon" in detail
    assert http.get(f"{base}/uncertainty", params={"version": 3}).status_code == 200
    diff = http.get(f"{base}/diff", params={"from": 1, "to": 2})
    assert diff.status_code == 200, diff.text
    # the report of version 3 (bad quality) shows version 2 (bad coverage) as the one replaced
    for path in (f"{base}/report", f"/ui/cameras/{stored_bad}", "/"):
        page = http.get(path)
        assert page.status_code == 200, (path, page.text[:300])
    camera_page = http.get(f"/ui/cameras/{stored_bad}").text
    assert "its covariance is left out" in camera_page
    assert "its quality figures are left out" in camera_page
    # the profile itself is served as stored, with the same warnings in its header
    bad = http.get(f"{base}/profile", params={"version": 2})
    assert bad.status_code == 200 and bad.json()["covariance"]["coverage"], bad.text
    assert bad.headers["warning"].startswith('299 undistort "') and (
        "its covariance is left out" in bad.headers["warning"]
    )
    assert "warning" not in http.get(f"{base}/profile", params={"version": 1}).headers


# -- points files ---------------------------------------------------------------------------


def _points(views: int = 3, **view0: Any) -> dict[str, Any]:
    cam = boards.camera()
    obj = cam.object_points[:, :2].tolist()
    items = [
        {"name": f"v{k}", "image_points": v.image_points.tolist(), "ids": list(range(len(obj)))}
        for k, v in enumerate(cam.views(0.0)[:views])
    ]
    items[0].update(view0)
    return {"format": 2, "image_size": list(cam.image_size), "object_points": obj, "views": items}


def _post_points(http: httpx.Client, body: str | bytes, route: str = "calibrations") -> Any:
    path = f"/cameras/{CAM}/{'verify' if route == 'verify' else 'calibrations'}"
    return http.post(path, files={"points": ("points.json", body, "application/json")})


def test_out_of_range_numbers_in_a_points_file_are_422_naming_the_field(
    http: httpx.Client,
) -> None:
    doc = _points()
    n = len(doc["views"][0]["ids"])
    cases = [
        (_points(ids=[2**63, *range(1, n)]), "views[0].ids[0]"),
        (_points(ids=[2**70, *range(1, n)]), "views[0].ids[0]"),
        (_points(image_points=[[10**400, 1.0], *doc["views"][0]["image_points"][1:]]), "[0][0]"),
    ]
    for body, field in cases:
        detail = json_error(_post_points(http, json.dumps(body)), 422, "invalid_input")
        assert field in detail and len(detail) < 300
    text = json.dumps(doc).replace('"image_size": [', '"image_size": [' + "1" * 5000 + ", ", 1)
    detail = json_error(_post_points(http, text), 422, "invalid_input")
    assert "image_size[0]" in detail


def test_a_points_file_is_bounded_before_and_while_it_is_parsed(http: httpx.Client) -> None:
    huge = b'{"views": [' + b"[1.0, 2.0], " * (POINTS_FILE_BYTES // 12) + b"]}"
    detail = json_error(_post_points(http, huge), 413, "too_large")
    assert "UNDISTORT_MAX_POINTS_FILE_BYTES" in detail
    many = json.dumps({"views": [{"image_points": [[1, 2]] * 20_000}]})
    assert len(many) < POINTS_FILE_BYTES
    detail = json_error(_post_points(http, many), 413, "too_large")
    assert "more than" in detail and "UNDISTORT_MAX_POINTS" in detail
    long_name = json.dumps(_points(name="x" * 1000))
    detail = json_error(_post_points(http, long_name), 422, "invalid_input")
    assert "name must be a text of 1 to 255" in detail


def test_a_verify_of_points_all_at_one_place_is_422(http: httpx.Client) -> None:
    doc = _points(views=1)
    view = doc["views"][0]
    view.pop("ids")
    view["object_points"] = [[1.0, 1.0]] * len(view["image_points"])
    detail = json_error(_post_points(http, json.dumps(doc), "verify"), 422, "invalid_input")
    assert "all one point or on one line" in detail


def test_grammar_fields_take_ascii_digits_only(http: httpx.Client) -> None:
    r = http.get(f"/cameras/{CAM}/uncertainty", params={"grid": "\u0661\u0662x\u0661\u0662"})
    json_error(r, 422, "invalid_input")
    assert http.get(f"/cameras/{CAM}/uncertainty", params={"grid": "12x12"}).status_code == 200


def test_the_server_lived_within_its_address_space(server: Server) -> None:
    assert server.proc.poll() is None
    assert "MemoryError" not in server.log.read_text()


def test_a_warning_header_quotes_what_a_document_put_in_its_text() -> None:
    """A stored document's text reaches the header escaped (RFC 7230 quoted-string), one
    line, Latin-1: never a header a client or proxy splits or refuses."""
    header = warning_headers('a "quoted" \\ value\r\nSet-Cookie: x=1', None, "π σ")["Warning"]
    assert header == (
        '299 undistort "a \\"quoted\\" \\\\ value  Set-Cookie: x=1", 299 undistort "? ?"'
    )
    assert warning_headers(None) == {}
