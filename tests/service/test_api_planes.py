"""The measurement-plane routes in-process: create, list, show, delete, maps, points, image.

The camera is tests.support.boards' (the simulator's 640x480 camera over a 9x6
chessboard of 1 mm squares); the calibrated profile comes from noisy exact points
of that camera (boards.fitted_profile, with a covariance), the true one has none.
References are the simulator's truth (the board's true pose and the true lens
projecting known plane points) and OpenCV's own chessboard detector on the metric
images; the library's own calls (calib.planes) are only used where the route
must give exactly what they give.
"""

from __future__ import annotations

import io
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from calib.models import make_model
from calib.planes import Plane, pixels_to_plane
from calib.points import project_points
from calib.profiles import Profile
from calib.targets.pointsfile import points_file
from service.main import create_app
from tests.support import boards
from tests.support.service import assert_error, make_settings, store_of

FORM = {"name": "belt", "pattern": "9x6", "square_size": "1"}


def _points_doc(view: int = 0, noise: float = 0.2, seed: int = 5, keep: Any = None) -> bytes:
    """A one-view points file of the boards' camera (noisy exact pixels; ``keep`` picks points)."""
    cam = boards.camera()
    v = cam.views(noise, np.random.default_rng(seed) if noise else None)[view]
    ids = np.arange(len(v.image_points))[keep if keep is not None else slice(None)]
    doc = points_file(cam.image_size, cam.object_points, [(v.name, v.image_points[ids], ids)])
    return doc.to_json().encode()


def _post_points(client: TestClient, camera: str, doc: bytes, **form: str) -> Any:
    data = {"name": "belt", **form}
    return client.post(
        f"/cameras/{camera}/planes",
        files={"points": ("p.json", doc, "application/json")},
        data=data,
    )


@pytest.fixture
def fitted(client: TestClient, camera: str) -> str:
    """CAM with version 1 the true profile (no covariance), version 2 (active) a calibrated one."""
    doc = boards.fitted_profile().to_json()
    assert client.put(f"/cameras/{camera}/profile", content=doc).status_code == 201
    return camera


@pytest.fixture
def belt(client: TestClient, fitted: str) -> dict[str, Any]:
    """The plane ``belt`` of CAM from board image 0 (chessboard 9x6, squares 1 mm)."""
    png = boards.board_pngs(1)[0][1]
    r = client.post(
        f"/cameras/{fitted}/planes", files={"image": ("b.png", png, "image/png")}, data=FORM
    )
    assert r.status_code == 201, r.text
    body: dict[str, Any] = r.json()
    return body


def _grid(step: float = 1.0, offset: float = 0.5) -> np.ndarray:
    g = np.meshgrid(np.arange(offset, 8, step), np.arange(offset, 5, step))
    return np.stack(g, -1).reshape(-1, 2)


def test_points_file_plane_measures_known_plane_points(client: TestClient, fitted: str) -> None:
    r = _post_points(client, fitted, _points_doc())
    assert r.status_code == 201, r.text
    plane = r.json()
    assert plane["profile_version"] == 2 and plane["current"] and plane["input_kind"] == "points"
    assert plane["n_points"] == 54 and plane["rms_px"] < 0.4 and plane["history"] == []
    assert plane["ambiguity"] is None and plane["target"] is None
    # the true pose of the simulator's view 0, to what the fitted profile allows (its
    # principal point and focal length are off the truth by a fraction of a percent, which
    # shifts the pose by as much: measured 0.07 mm at 16 mm); the plane points below are
    # what a measurement gets, and those are far closer
    cam = boards.camera()
    np.testing.assert_allclose(plane["rvec"], cam.rvecs[0], atol=0.02)
    np.testing.assert_allclose(plane["tvec"], cam.tvecs[0], atol=0.2)
    assert plane["region"] == [0.0, 0.0, 8.0, 5.0]
    # plane points between the corners (not in the view), projected by the true camera
    g = _grid()
    P = np.concatenate([g, np.zeros((len(g), 1))], axis=1)
    pixels = project_points(P, cam.rvecs[0], cam.tvecs[0], cam.intrinsics, cam.model)
    r = client.post(f"/cameras/{fitted}/planes/belt/points", json={"points": pixels.tolist()})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["direction"] == "undistort" and body["version"] == 2 and all(body["valid"])
    got, sigma = np.asarray(body["points"]), np.asarray(body["sigma"])
    err = np.abs(got - g)
    # 0.2 px noise on a 1 mm board seen at ~15 mm: errors of a few um; the predicted
    # sigma says how many (measured: max error 0.0025 mm, 2.2 sigma)
    assert err.max() < 0.01 and (err <= 4 * sigma).all(), (err.max(), (err / sigma).max())
    assert body["plane"] == "belt"
    # and back: the mm to raw pixels
    r = client.post(
        f"/cameras/{fitted}/planes/belt/points",
        json={"points": got.tolist(), "direction": "distort", "sigma": False},
    )
    back = r.json()
    assert r.status_code == 200 and back["sigma"] is None and all(back["valid"])
    np.testing.assert_allclose(back["points"], pixels, atol=1e-6)


def test_image_plane_frame_is_the_detected_target(
    client: TestClient, fitted: str, belt: dict[str, Any]
) -> None:
    assert belt["input_kind"] == "images" and belt["target"]["pattern"] == "9x6"
    assert belt["n_points"] == 54 and belt["rms_px"] < 0.2 and belt["profile_version"] == 2
    assert belt["mm_per_pixel"] is not None and 0.005 < belt["mm_per_pixel"] < 0.1
    # the detected corners, as measured by the plane: 1 mm apart whatever the frame
    cam = boards.camera()
    exact = cam.project()[0]
    r = client.post(f"/cameras/{fitted}/planes/belt/points", json={"points": exact.tolist()})
    mm = np.asarray(r.json()["points"]).reshape(6, 9, 2)
    steps = np.linalg.norm(np.diff(mm, axis=1), axis=-1)
    np.testing.assert_allclose(steps, 1.0, atol=0.01)
    listed = client.get(f"/cameras/{fitted}/planes").json()
    assert [p["name"] for p in listed] == ["belt"] and "history" not in listed[0]
    shown = client.get(f"/cameras/{fitted}/planes/belt").json()
    assert shown["rvec"] == belt["rvec"] and len(shown["covariance"]) == 6


def test_thickness_moves_the_plane_away_from_the_camera(client: TestClient, fitted: str) -> None:
    thin = _post_points(client, fitted, _points_doc(noise=0.0)).json()
    thick = _post_points(client, fitted, _points_doc(noise=0.0), thickness="3").json()
    R = cv2.Rodrigues(np.asarray(thin["rvec"]))[0]
    normal = R[:, 2] * np.sign(R[:, 2] @ np.asarray(thin["tvec"]))
    moved = np.asarray(thick["tvec"]) - np.asarray(thin["tvec"])
    # the same view: the plane 3 mm further along the target's normal (exact pixels)
    np.testing.assert_allclose(moved, 3.0 * normal, atol=1e-6)
    assert thick["thickness"] == 3.0


def test_replacing_a_plane_answers_200_and_restarts_it(client: TestClient, fitted: str) -> None:
    assert _post_points(client, fitted, _points_doc()).status_code == 201
    r = _post_points(client, fitted, _points_doc(view=1))
    assert r.status_code == 200 and r.json()["history"] == []
    assert len(client.get(f"/cameras/{fitted}/planes").json()) == 1
    assert client.delete(f"/cameras/{fitted}/planes/belt").status_code == 204
    assert client.get(f"/cameras/{fitted}/planes").json() == []
    assert_error(client.delete(f"/cameras/{fitted}/planes/belt"), 404, "not_found", "belt")


def test_metric_maps_show_squares_at_square_over_s_pixels(
    client: TestClient, fitted: str, belt: dict[str, Any]
) -> None:
    s, region = 0.02, (-1.0, -1.0, 9.0, 6.0)  # about the raw image's own scale
    query = {"mm_per_pixel": s, "region": ",".join(map(str, region))}
    url = f"/cameras/{fitted}/planes/belt/maps"
    r = client.get(url, params=query)
    assert r.status_code == 200, r.text
    assert r.headers["x-profile-version"] == "2"
    npz = np.load(io.BytesIO(r.content))
    assert npz["map1"].shape == (350, 500)  # round(10 / 0.02) wide, round(7 / 0.02) high
    np.testing.assert_allclose(npz["region"], region)
    metric = cv2.remap(boards.board_image(0), npz["map1"], npz["map2"], cv2.INTER_LINEAR)
    found, corners = cv2.findChessboardCorners(metric, (9, 6))
    assert found
    corners = cv2.cornerSubPix(
        metric,
        corners,
        (5, 5),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3),
    ).reshape(6, 9, 2)
    # plane point (X, Y) is at pixel ((X - X0) / s, (Y - Y0) / s): squares of 50 px, rows
    # straight. OpenCV's corners in the resampled image scatter by a quarter pixel
    # (measured: mean step 50.008 px, worst 0.26 px off, 0.005 mm)
    d = np.linalg.norm(np.diff(corners, axis=1), axis=-1)
    assert abs(d.mean() - 1.0 / s) < 0.05 and np.abs(d - 1.0 / s).max() < 0.5, d
    for row in corners:
        fit = np.polyfit(row[:, 0], row[:, 1], 1)
        assert np.abs(np.polyval(fit, row[:, 0]) - row[:, 1]).max() < 0.3
    # the same maps again: the cache, then 304 on the ETag
    again = client.get(url, params=query)
    assert again.content == r.content and again.headers["etag"] == r.headers["etag"]
    etag = r.headers["etag"]
    assert client.get(url, params=query, headers={"If-None-Match": etag}).status_code == 304
    other = client.get(url, params={**query, "mm_per_pixel": 0.1})
    assert other.headers["etag"] != etag
    assert np.load(io.BytesIO(other.content))["map1"].shape == (70, 100)


def test_metric_image_is_the_maps_applied(
    client: TestClient, fitted: str, belt: dict[str, Any]
) -> None:
    query = {"mm_per_pixel": 0.05, "region": "-1,-1,9,6"}
    png = boards.board_pngs(1)[0][1]
    r = client.post(
        f"/cameras/{fitted}/planes/belt/image",
        params=query,
        content=png,
        headers={"Content-Type": "image/png"},
    )
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png" and r.headers["x-profile-version"] == "2"
    image = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED)
    npz = np.load(
        io.BytesIO(client.get(f"/cameras/{fitted}/planes/belt/maps", params=query).content)
    )
    expected = cv2.remap(
        boards.board_image(0), npz["map1"], npz["map2"], cv2.INTER_LINEAR, cv2.BORDER_CONSTANT
    )
    assert image.shape == (140, 200) and np.abs(image.astype(int) - expected).max() <= 1
    small = cv2.imencode(".png", np.zeros((100, 100), np.uint8))[1].tobytes()
    assert_error(
        client.post(f"/cameras/{fitted}/planes/belt/image", params=query, content=small),
        422,
        "invalid_input",
        "100x100",
        "640x480",
    )


def test_planes_follow_the_active_version(client: TestClient, fitted: str) -> None:
    assert _post_points(client, fitted, _points_doc()).status_code == 201
    url = f"/cameras/{fitted}/planes/belt"
    before = client.get(url).json()
    # version 3: the true lens with k2 moved (another document), made active by the import
    assert (
        client.put(
            f"/cameras/{fitted}/profile", content=boards.profile_variant(3).to_json()
        ).status_code
        == 201
    )
    after = client.get(url).json()
    assert after["profile_version"] == 3 and after["current"] and after["failure"] is None
    [change] = after["history"]
    assert change["version"] == 3 and change["from_version"] == 2 and change["error"] is None
    assert after["rvec"] != before["rvec"]
    # the change recorded is where the plane's corners moved in the camera frame
    corners = np.array([[0, 0, 0], [8, 0, 0], [8, 5, 0], [0, 5, 0]], dtype=float)

    def placed(p: dict[str, Any]) -> np.ndarray:
        R = cv2.Rodrigues(np.asarray(p["rvec"]))[0]
        return corners @ R.T + np.asarray(p["tvec"])

    moved = np.linalg.norm(placed(after) - placed(before), axis=1)
    np.testing.assert_allclose(change["change"]["distance_mm"], moved, rtol=1e-9, atol=1e-12)
    # back to version 2 (a rollback): estimated again, from the same view
    r = client.post(f"/cameras/{fitted}/profile/activate", json={"version": 2})
    assert r.status_code == 200
    back = client.get(url).json()
    assert back["profile_version"] == 2 and len(back["history"]) == 2
    np.testing.assert_allclose(back["rvec"], before["rvec"], atol=1e-9)
    # activating the active version again changes nothing
    assert (
        client.post(f"/cameras/{fitted}/profile/activate", json={"version": 2}).status_code == 200
    )
    assert len(client.get(url).json()["history"]) == 2


def test_a_version_that_gives_no_pose_keeps_the_old_one(client: TestClient, fitted: str) -> None:
    assert _post_points(client, fitted, _points_doc()).status_code == 201
    url = f"/cameras/{fitted}/planes/belt"
    before = client.get(url).json()
    # a lens of pincushion distortion instead of the barrel one: the view's RMS under it is
    # 2.6 px, over the default threshold of 2 px (a focal length far off is no test: the
    # pose's distance makes up for it)
    wrong = Profile(boards.K_TRUE, make_model("r2r4", {"k1": 0.3, "k2": 0.05}), boards.SIZE)
    assert client.put(f"/cameras/{fitted}/profile", content=wrong.to_json()).status_code == 201
    after = client.get(url).json()
    assert after["profile_version"] == 2 and not after["current"]
    assert "version 3" in after["failure"] and "rms" in after["failure"].lower()
    assert after["rvec"] == before["rvec"]
    [entry] = after["history"]
    assert entry["version"] == 3 and entry["reason"] == "rms_too_high" and entry["change"] is None
    # what the plane gives is still of version 2, whose pose it keeps
    r = client.get(f"{url}/maps", params={"mm_per_pixel": 0.1, "region": "0,0,8,5"})
    assert r.headers["x-profile-version"] == "2"
    listed = client.get(f"/cameras/{fitted}/planes").json()
    assert listed[0]["failure"] == after["failure"]
    page = client.get(f"/ui/cameras/{fitted}")
    assert "belt" in page.text and "not the active version" in page.text


def test_profile_without_covariance_says_to_recalibrate(client: TestClient, camera: str) -> None:
    r = _post_points(client, camera, _points_doc())  # the true profile: no covariance
    assert r.status_code == 201, r.text
    url = f"/cameras/{camera}/planes/belt/points"
    assert_error(
        client.post(url, json={"points": [[320.0, 240.0]]}),
        422,
        "invalid_input",
        "covariance",
        "recalibrate",
    )
    r = client.post(url, json={"points": [[320.0, 240.0]], "sigma": False})
    assert r.status_code == 200 and r.json()["sigma"] is None
    profile = boards.true_profile()
    plane = Plane.from_dict(store_of(client).get_plane(camera, "belt").document)
    expected = pixels_to_plane(profile, plane, [[320.0, 240.0]], sources=()).points
    np.testing.assert_allclose(r.json()["points"], expected, rtol=1e-12)


def test_view_that_gives_no_pose_stores_nothing(
    client: TestClient, fitted: str, unchanged: None
) -> None:
    assert_error(
        _post_points(client, fitted, _points_doc(keep=slice(0, 4))),
        422,
        "invalid_input",
        "too_few_points",
    )
    assert_error(  # one row of the board: points on a line
        _post_points(client, fitted, _points_doc(keep=slice(0, 9))),
        422,
        "invalid_input",
        "degenerate",
    )
    assert_error(
        _post_points(client, fitted, _points_doc(noise=3.0), max_rms_px="0.5"),
        422,
        "invalid_input",
        "rms_too_high",
    )
    blank = cv2.imencode(".png", np.full((480, 640), 200, np.uint8))[1].tobytes()
    r = client.post(
        f"/cameras/{fitted}/planes", files={"image": ("blank.png", blank, "image/png")}, data=FORM
    )
    assert_error(r, 422, "invalid_input", "not found", "blank.png")


def test_bad_inputs_are_named(client: TestClient, fitted: str, unchanged: None) -> None:
    url = f"/cameras/{fitted}/planes"
    doc = ("p.json", _points_doc(), "application/json")
    png = ("b.png", boards.board_pngs(1)[0][1], "image/png")
    assert_error(client.post(url, data=FORM), 422, "invalid_input", "either")
    assert_error(
        client.post(url, files={"image": png, "points": doc}, data=FORM), 422, "invalid_input"
    )
    assert_error(
        client.post(url, files={"image": png}, data={"name": "x"}), 422, "invalid_input", "pattern"
    )
    for name in ("../x", "a b", "x" * 65, "", ".hidden", "ü"):
        r = client.post(url, files={"points": doc}, data={"name": name})
        assert_error(r, 422, "invalid_input")
    for thickness in ("-1", "nan", "1e9"):
        r = client.post(url, files={"points": doc}, data={"name": "x", "thickness": thickness})
        assert_error(r, 422, "invalid_input")
    cam = boards.camera()
    two_views = points_file(
        boards.SIZE, cam.object_points, [(v.name, v.image_points) for v in cam.views()[:2]]
    )
    r = client.post(
        url, files={"points": ("p.json", two_views.to_json().encode(), "application/json")},
        data={"name": "x"},
    )  # fmt: skip
    assert_error(r, 422, "invalid_input", "2 views", "one view")
    doc2 = points_file(  # the view of a 1280x960 image: not the camera's
        (1280, 960), cam.object_points, [("v", 2 * cam.project()[0])]
    )
    r = client.post(
        url, files={"points": ("p.json", doc2.to_json().encode(), "application/json")},
        data={"name": "x"},
    )  # fmt: skip
    assert_error(r, 422, "invalid_input", "1280x960", "640x480")
    assert_error(
        client.post("/cameras/nobody/planes", files={"points": doc}, data={"name": "x"}),
        404,
        "not_found",
        "nobody",
    )


def test_bad_queries_are_named(client: TestClient, fitted: str, belt: dict[str, Any]) -> None:
    maps = f"/cameras/{fitted}/planes/belt/maps"
    for s in ("0", "-1", "nan", "inf", "x"):
        assert_error(
            client.get(maps, params={"mm_per_pixel": s, "region": "0,0,8,5"}), 422, "invalid_input"
        )
    for region in ("1,2,3", "a,b,c,d", "0,0,-1,5", "0,5,8,5", "nan,0,1,1", "0,0,1e999,1", ""):
        r = client.get(maps, params={"mm_per_pixel": 0.1, "region": region})
        assert_error(r, 422, "invalid_input")
    assert_error(  # under one pixel
        client.get(maps, params={"mm_per_pixel": 10, "region": "0,0,1,1"}), 422, "invalid_input"
    )
    huge = client.get(maps, params={"mm_per_pixel": 0.001, "region": "0,0,1000,1000"})
    assert_error(huge, 413, "too_large", "UNDISTORT_MAX_MAP_PIXELS", str(32 * 2**20))
    image = f"/cameras/{fitted}/planes/belt/image"
    r = client.post(image, params={"mm_per_pixel": 0.001, "region": "0,0,1000,1000"}, content=b"x")
    assert_error(r, 413, "too_large", "UNDISTORT_MAX_MAP_PIXELS")
    assert_error(client.get(f"/cameras/{fitted}/planes/nothing"), 404, "not_found", "nothing")
    assert_error(client.get(f"/cameras/{fitted}/planes/a%20b"), 422, "invalid_input")
    points = f"/cameras/{fitted}/planes/belt/points"
    for body in (
        {"points": [[1.0]]},
        {"points": [[1.0, 2.0]], "direction": "sideways"},
        {"points": [[1.0, 2.0]], "extra": 1},
        {"points": [["1", 2.0]]},
        {"points": [[[1.0, 2.0]]]},
    ):
        assert_error(client.post(points, json=body), 422, "invalid_input")
    # a plane of another camera is not this camera's
    assert client.post("/cameras", json={"id": "other"}).status_code == 201
    doc = boards.fitted_profile().to_json()
    assert client.put("/cameras/other/profile", content=doc).status_code == 201
    assert_error(client.get("/cameras/other/planes/belt"), 404, "not_found", "other", "belt")
    assert_error(
        client.post("/cameras/other/planes/belt/points", json={"points": [[1.0, 2.0]]}),
        404,
        "not_found",
    )
    assert client.get("/cameras/other/planes").json() == []


def test_deleting_the_camera_deletes_its_planes(
    client: TestClient, fitted: str, belt: dict[str, Any]
) -> None:
    assert client.delete(f"/cameras/{fitted}").status_code == 204
    assert client.post("/cameras", json={"id": fitted}).status_code == 201
    assert client.get(f"/cameras/{fitted}/planes").json() == []


@pytest.fixture
def guarded(tmp_path: Any) -> Any:
    settings = make_settings(tmp_path, read_tokens="r", write_tokens="w", admin_tokens="a")
    with TestClient(create_app(settings)) as c:
        admin = {"Authorization": "Bearer a"}
        assert c.post("/cameras", json={"id": "cam"}, headers=admin).status_code == 201
        doc = boards.fitted_profile().to_json()
        assert c.put("/cameras/cam/profile", content=doc, headers=admin).status_code == 201
        r = c.post(
            "/cameras/cam/planes",
            files={"points": ("p.json", _points_doc(), "application/json")},
            data={"name": "belt"},
            headers=admin,
        )
        assert r.status_code == 201, r.text
        yield c


@pytest.mark.parametrize(
    ("token", "allowed"),
    [(None, set()), ("r", {"read"}), ("w", {"read", "write"}), ("a", {"read", "write", "admin"})],
)
def test_roles_as_the_routes_they_resemble(
    guarded: TestClient, token: str | None, allowed: set[str]
) -> None:
    headers = {} if token is None else {"Authorization": f"Bearer {token}"}
    query = {"mm_per_pixel": 0.1, "region": "0,0,8,5"}
    calls = [
        ("read", "GET", "/cameras/cam/planes", {}),
        ("read", "GET", "/cameras/cam/planes/belt", {}),
        ("read", "GET", "/cameras/cam/planes/belt/maps", {"params": query}),
        ("read", "POST", "/cameras/cam/planes/belt/points", {"json": {"points": [[1.0, 2.0]]}}),
        ("read", "POST", "/cameras/cam/planes/belt/image", {"params": query, "content": b""}),
        ("write", "POST", "/cameras/cam/planes", {"data": {"name": "x"}}),
        ("admin", "DELETE", "/cameras/cam/planes/nothing", {}),
    ]
    for need, method, path, kw in calls:
        r = guarded.request(method, path, headers=headers, **kw)
        if need in allowed:
            assert r.status_code not in (401, 403), (need, path, r.text)
        else:
            assert r.status_code == (401 if token is None else 403), (need, path, r.text)


def test_the_report_shows_the_planes_of_its_version(
    client: TestClient, fitted: str, belt: dict[str, Any]
) -> None:
    # The extent's reference: the 9x6 chessboard of 1 mm squares the plane was made from.
    from calib.targets import ChessboardTarget

    obj = ChessboardTarget((9, 6), 1.0).object_points()
    lo, hi = obj[:, :2].min(axis=0), obj[:, :2].max(axis=0)
    r = client.get(f"/cameras/{fitted}/report")
    assert r.status_code == 200 and r.headers["x-profile-version"] == "2"
    page = r.text
    assert 'id="plane-belt"' in page
    assert f"X {lo[0]:.4g} to {hi[0]:.4g} mm, Y {lo[1]:.4g} to {hi[1]:.4g} mm" in page
    assert f"{belt['mm_per_pixel']:.4g} mm per pixel at the image centre" in page
    assert "whose pose is of profile version 2" in page
    assert "max" in page.split('id="plane-belt"')[1]  # version 2 has a covariance: mm sigma
    # version 1 (the true profile): the plane is not of it
    v1 = client.get(f"/cameras/{fitted}/report", params={"version": 1})
    assert v1.status_code == 200 and 'id="plane-belt"' not in v1.text
    # the page changes with the planes: a new ETag, and no figure once deleted
    assert client.delete(f"/cameras/{fitted}/planes/belt").status_code == 204
    gone = client.get(f"/cameras/{fitted}/report")
    assert gone.headers["etag"] != r.headers["etag"] and 'id="plane-belt"' not in gone.text
