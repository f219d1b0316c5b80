"""Calibration targets over HTTP on a real server: ChArUco with partial views, bad target
descriptions, and the detection cache shared by uploads of the same bytes under other
names and cameras (issue 12: the report answered 500 and job results showed another
camera's file names)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

from tests.support import boards
from tests.support.server import Server, serving
from tests.support.service import assert_error, wait_job

CHESSBOARD = {"pattern": "9x6", "square_size": "1.0", "model": "r2r4"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(tmp_path_factory.mktemp("targets"), {"UNDISTORT_JOB_WORKERS": "1"}) as s:
        yield s


def _files(named: list[tuple[str, bytes]]) -> list[tuple[str, tuple[str, bytes, str]]]:
    return [("images", (n, b, "image/png")) for n, b in named]


def _calibrate(http: Any, camera: str, named: list[tuple[str, bytes]], form: dict) -> Any:
    r = http.post(f"/cameras/{camera}/calibrations", files=_files(named), data=form)
    assert r.status_code == 202, r.text
    return wait_job(http.get, r.json()["calibration_id"])


def test_same_images_under_other_names_keep_their_own_names(
    server: Server, board_images: list[tuple[str, bytes]]
) -> None:
    with server.client() as http:
        for cam in ("cam-a", "cam-b"):
            assert http.post("/cameras", json={"id": cam}).status_code == 201
        images = board_images[:4]
        a = _calibrate(http, "cam-a", [(f"a-{n}", b) for n, b in images], CHESSBOARD)
        assert a["status"] == "succeeded", a["error"]
        # The same bytes for another camera, named otherwise: their detections come
        # from the cache, but every name is this upload's.
        b_names = [f"b-{n}" for n, _ in images]
        b = _calibrate(
            http, "cam-b", list(zip(b_names, [d for _, d in images], strict=True)), CHESSBOARD
        )
        assert b["status"] == "succeeded", b["error"]
        assert [d["name"] for d in b["detections"]] == b_names
        assert [d["name"] for d in b["result"]["detections"]] == b_names
        assert [v["name"] for v in b["result"]["views"]] == b_names
        listing = http.get("/cameras/cam-b/calibrations")
        assert listing.status_code == 200
        for text in (json.dumps(b), listing.text):
            assert "a-view" not in text  # nothing of camera A in camera B's results
        # The report of B's version (its first image found by this job's name) is drawn.
        report = http.get("/cameras/cam-b/report")
        assert report.status_code == 200, report.text[:300]
        assert "b-view0.png" in report.text and "a-view" not in report.text
        assert http.get("/cameras/cam-a/report").status_code == 200


def test_charuco_with_partial_views_calibrates(server: Server) -> None:
    named = list(boards.charuco_pngs())
    form = {**{k: str(v) for k, v in boards.CHARUCO.items()}, "model": "r1r2"}
    with server.client() as http:
        assert http.post("/cameras", json={"id": "charuco-cam"}).status_code == 201
        job = _calibrate(http, "charuco-cam", named, form)
        assert job["status"] == "succeeded", job["error"]
        assert job["options"]["target"] == "charuco"
        assert job["options"]["dictionary"] == "DICT_5X5_100"
        counts = [d["corners"] for d in job["detections"]]
        full = 9 * 6  # inner corners of 10x7 squares
        assert all(d["detected"] for d in job["detections"])
        assert counts[0] > 0.9 * full and counts[3] < 0.5 * full, counts  # view 3 partly covered
        assert job["result"]["N"] == sum(counts)
        # The truth: fx = fy = 520 (tests.support.boards); a fraction of a percent.
        assert job["result"]["intrinsics"]["alpha"] == pytest.approx(520.0, rel=3e-3)
        assert http.get("/cameras/charuco-cam/report").status_code == 200
        # A refit from the stored inputs keeps the target and reuses its detections.
        r = http.post(
            "/cameras/charuco-cam/calibrations",
            data={"inputs_from": job["id"], "model": "r2r4"},
        )
        assert r.status_code == 202, r.text
        refit = wait_job(http.get, r.json()["calibration_id"])
        assert refit["status"] == "succeeded", refit["error"]
        assert refit["options"]["target"] == "charuco"
        assert [d["corners"] for d in refit["detections"]] == counts


@pytest.mark.parametrize(
    ("form", "words"),
    [
        (
            {**boards.CHARUCO, "dictionary": "DICT_9X9_1"},
            ("unknown ArUco dictionary", "DICT_9X9_1"),
        ),
        ({**boards.CHARUCO, "marker_size": 25.0}, ("marker size 25", "smaller than the square")),
        ({**boards.CHARUCO, "marker_size": None}, ("marker size",)),
        ({**boards.CHARUCO, "pattern": "40x40"}, ("800 markers", "DICT_5X5_100")),
        (
            {
                "target": "chessboard",
                "pattern": "9x6",
                "square_size": 1.0,
                "dictionary": "DICT_5X5_100",
            },
            ("only apply to a charuco",),
        ),
        ({"target": "dots", "pattern": "9x6", "square_size": 1.0}, ("target",)),
        (
            {"target": "circles", "pattern": "9x6", "square_size": 1.0, "legacy": "true"},
            ("legacy only apply to a charuco",),
        ),
        ({"target": "acircles", "pattern": "4", "square_size": 1.0}, ("pattern",)),
    ],
)
def test_bad_target_descriptions_are_refused_and_nothing_is_stored(
    server: Server, form: dict, words: tuple[str, ...]
) -> None:
    named = list(boards.charuco_pngs())[:3]
    data = {k: str(v) for k, v in form.items() if v is not None}
    with server.client() as http:
        http.post("/cameras", json={"id": "refused"})
        r = http.post("/cameras/refused/calibrations", files=_files(named), data=data)
        assert_error(r, 422, "invalid_input", *words)
        listing = http.get("/cameras/refused/calibrations")
        assert listing.status_code == 200
        body = listing.json()
        assert (body if isinstance(body, list) else body["items"]) == []


def test_wrong_pattern_fails_the_job_listing_every_image(server: Server) -> None:
    named = list(boards.charuco_pngs())[:3]
    form = {**{k: str(v) for k, v in boards.CHARUCO.items()}, "pattern": "5x4", "model": "r2r4"}
    with server.client() as http:
        assert http.post("/cameras", json={"id": "wrong-pattern"}).status_code == 201
        job = _calibrate(http, "wrong-pattern", named, form)
        assert job["status"] == "failed"
        assert "need at least 3 images with the charuco 5x4 found, got 0 of 3" in job["error"]
        for name, _ in named:
            assert f"{name}: markers with ids up to" in job["error"]
        assert "does the pattern match the board?" in job["error"]
        assert [d["detected"] for d in job["detections"]] == [False] * 3
        # The inputs are kept: a retry with the right pattern needs no new upload.
        r = http.post(
            "/cameras/wrong-pattern/calibrations",
            data={
                "inputs_from": job["id"],
                **{k: str(v) for k, v in boards.CHARUCO.items()},
                "model": "r2r4",
            },
        )
        assert r.status_code == 202, r.text
        assert wait_job(http.get, r.json()["calibration_id"])["status"] == "succeeded"


def test_python_client_calibrates_a_charuco_board(server: Server) -> None:
    from service.client import CalibrationFailedError, UndistortClient

    named = list(boards.charuco_pngs())
    c = boards.CHARUCO
    with UndistortClient(server.url) as client:
        client.create_camera("client-charuco")
        job = client.calibrate(
            "client-charuco",
            named,
            str(c["pattern"]),
            float(c["square_size"]),  # type: ignore[arg-type]
            model="r1r2",
            target="charuco",
            marker_size=float(c["marker_size"]),  # type: ignore[arg-type]
            dictionary=str(c["dictionary"]),
        )
        assert job["status"] == "succeeded" and job["options"]["target"] == "charuco"
        with pytest.raises(CalibrationFailedError, match="charuco 5x4 found"):
            client.calibrate(
                "client-charuco",
                named[:3],
                "5x4",
                20.0,
                target="charuco",
                marker_size=15.0,
                dictionary="DICT_5X5_100",
            )


def test_points_file_format_2_with_partial_views(server: Server) -> None:
    """The ChArUco detections as a format 2 points file (ids into the board's points):
    the service calibrates the partial views it expresses."""
    from calib.targets import decode_image, target_from_dict
    from calib.targets.pointsfile import points_file

    board = target_from_dict(boards.CHARUCO)
    detections = [board.detect(decode_image(b, n), n) for n, b in boards.charuco_pngs()]
    doc = points_file(
        (640, 480),
        board.object_points(),
        [(d.name, d.corners, d.ids) for d in detections if d.corners is not None],
    )
    assert any(len(v.image_points) < len(board.object_points()) for v in doc.views)
    with server.client() as http:
        assert http.post("/cameras", json={"id": "points-v2"}).status_code == 201
        files = {"points": ("partial.json", doc.to_json().encode(), "application/json")}
        r = http.post("/cameras/points-v2/calibrations", files=files, data={"model": "r1r2"})
        assert r.status_code == 202, r.text
        job = wait_job(http.get, r.json()["calibration_id"])
        assert job["status"] == "succeeded", job["error"]
        assert job["result"]["N"] == sum(len(v.image_points) for v in doc.views)
        bad = json.loads(doc.to_json())
        bad["views"][0]["ids"][0] = 10_000
        files = {"points": ("bad.json", json.dumps(bad).encode(), "application/json")}
        assert_error(
            http.post("/cameras/points-v2/calibrations", files=files),
            422,
            "invalid_input",
            "ids must lie in 0..53",
        )
