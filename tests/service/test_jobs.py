"""Calibration jobs through the API, run by real worker processes."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.exc import OperationalError

from calib.calibration import calibrate
from calib.targets import ChessboardTarget, decode_image, views_from_detections
from service.db import ServerRow
from service.jobs import JobRunner
from service.main import create_app
from service.migrations import upgrade
from service.options import CalibrationOptions
from service.records import RELEASED_STAGE, Claim, Upload
from service.settings import Settings
from service.store import Store
from service.worker import run_calibration
from tests.support import boards
from tests.support.jobs import job_workers
from tests.support.procs import alive
from tests.support.server import wait_for
from tests.support.service import (
    FORM,
    assert_error,
    files,
    make_settings,
    png,
    png_header,
    snapshot,
    store_of,
    wait_job,
)

CAM = "cam1"


@pytest.fixture
def cam(client: TestClient) -> str:
    client.post("/cameras", json={"id": CAM})
    return CAM


def post(client: TestClient, images: list[tuple[str, bytes]], **form: Any) -> Any:
    return client.post(f"/cameras/{CAM}/calibrations", files=files(images), data={**FORM, **form})


def test_calibration_creates_the_profile_it_reports(
    client: TestClient, cam: str, board_images: list[tuple[str, bytes]]
) -> None:
    r = post(client, board_images, model="r2r4")
    assert r.status_code == 202 and r.json()["status"] == "queued"
    job = wait_job(client.get, r.json()["calibration_id"])
    assert job["status"] == "succeeded", job["error"]
    assert job["progress"] == {
        "stage": "done",
        "images_done": 6,
        "images_total": 6,
        "fraction": 1.0,
    }
    assert [d["detected"] for d in job["detections"]] == [True] * 6
    assert {d["corners"] for d in job["detections"]} == {54}
    assert job["profile_version"] == 1 and job["attempts"] == 1
    # the same numbers as the library on the same images
    board = ChessboardTarget(boards.PATTERN, 1.0)
    dets = [board.detect(decode_image(b, n), n) for n, b in board_images]
    ref = calibrate(views_from_detections(dets, board)[0], boards.SIZE, "r2r4")
    profile = client.get(f"/cameras/{cam}/profile").json()
    assert profile["params"] == pytest.approx(ref.model.params, rel=1e-9)  # type: ignore[union-attr]
    assert job["result"]["rms"] == pytest.approx(ref.rms, rel=1e-9)  # type: ignore[union-attr]
    assert profile["params"]["k1"] == pytest.approx(-0.18, abs=0.01)
    listed = client.get(f"/cameras/{cam}/calibrations").json()
    assert [j["id"] for j in listed] == [job["id"]]
    wait_for(
        lambda: (
            'undistort_calibration_jobs_total{event="succeeded"} 1.0' in client.get("/metrics").text
        ),
        10,
        "the job metrics",
    )
    assert 'undistort_calibration_jobs_total{event="queued"} 1.0' in client.get("/metrics").text


def test_refit_other_models_without_upload(
    client: TestClient, cam: str, board_images: list[tuple[str, bytes]]
) -> None:
    first = wait_job(client.get, post(client, board_images, model="r2r4").json()["calibration_id"])
    store = store_of(client)
    detections = snapshot(store)["detections"]
    assert len(detections) == 6
    r = client.post(
        f"/cameras/{cam}/calibrations", data={"inputs_from": first["id"], "model": "auto"}
    )
    assert r.status_code == 202, r.text
    job = wait_job(client.get, r.json()["calibration_id"])
    assert job["status"] == "succeeded", job["error"]
    assert job["options"]["pattern"] == "9x6" and job["profile_version"] == 2
    assert set(job["result"]["selection"]) >= {"auto"}
    assert len(job["result"]["fits"]) >= 3  # the model-selection table
    assert snapshot(store)["detections"] == detections  # nothing detected again
    assert len(snapshot(store)["blobs"]) == 6  # nothing uploaded again
    profile = client.get(f"/cameras/{cam}/profile").json()
    assert profile["model"] == job["result"]["fits"][job["result"]["selection"]["auto"]]["model"]


def test_boards_not_found_fails_the_job_with_reasons(client: TestClient, cam: str) -> None:
    blank = [
        (f"blank{i}.png", cv2.imencode(".png", np.full((480, 640), 200 + i, np.uint8))[1].tobytes())
        for i in range(3)
    ]
    job = wait_job(client.get, post(client, blank).json()["calibration_id"])
    assert job["status"] == "failed" and "not found" in job["error"]
    assert [d["detected"] for d in job["detections"]] == [False] * 3
    assert client.get(f"/cameras/{cam}").json()["versions"] == 0


def with_camera(store: Store) -> Store:
    """``store`` migrated, with the camera CAM."""
    upgrade(store.engine)
    store.create_camera(CAM)
    return store


def queue_board_job(
    store: Store, board_images: list[tuple[str, bytes]], model: str = "r2r4"
) -> str:
    """A calibration of the rendered boards for CAM queued in ``store``; its id."""
    options = {"model": model, "segments": 2, "pattern": "9x6", "square_size": 1.0}
    images = [Upload(n, b) for n, b in board_images]
    return store.create_job(CAM, CalibrationOptions.from_dict(options), "images", images).id


def claim_board_job(store: Store, board_images: list[tuple[str, bytes]]) -> Claim:
    """A board calibration queued in ``store`` and claimed by a server registered for it."""
    sid = store.register_server()
    cid = queue_board_job(store, board_images)
    claim = store.claim_next(sid, lease_seconds=60)
    assert claim is not None and claim.cid == cid
    return claim


def test_a_dead_servers_job_is_taken_over_from_stored_inputs(
    settings: Settings, board_images: list[tuple[str, bytes]]
) -> None:
    # A server that claimed a job and died running it (its heartbeat stopped, its row
    # was removed as gone).
    dead = with_camera(Store(settings.url))
    claim = claim_board_job(dead, board_images)
    dead.unregister_server(claim.server_id)
    dead.close()
    with TestClient(create_app(settings)) as client:  # start-up finds it and runs it again
        done = wait_job(client.get, claim.cid)
        assert (done["status"], done["attempts"], done["profile_version"]) == (
            "succeeded",
            2,
            1,
        ), done["error"]
        assert_error(client.post(f"/calibrations/{claim.cid}/retry"), 409, "conflict", "succeeded")
        assert_error(client.post(f"/calibrations/{claim.cid}/cancel"), 409, "conflict", "succeeded")


def test_points_file_calibration(
    client: TestClient, cam: str, board_images: list[tuple[str, bytes]]
) -> None:
    import json

    dets = [
        ChessboardTarget(boards.PATTERN, 1.0).detect(decode_image(b, n), n) for n, b in board_images
    ]
    from calib.targets import board_points

    obj = board_points(boards.PATTERN, 1.0)[:, :2].tolist()
    doc = {
        "image_size": list(boards.SIZE),
        "object_points": obj,
        "views": [
            {"name": d.name, "image_points": d.corners.tolist()}
            for d in dets
            if d.corners is not None
        ],
    }
    r = client.post(
        f"/cameras/{cam}/calibrations",
        files={"points": ("points.json", json.dumps(doc).encode(), "application/json")},
        data={"model": "r2r4"},
    )
    assert r.status_code == 202, r.text
    job = wait_job(client.get, r.json()["calibration_id"])
    assert job["status"] == "succeeded", job["error"]
    assert job["input_kind"] == "points" and job["detections"][0]["name"] == "points.json"


def test_wide_angle_points_calibrate_to_an_angular_profile(client: TestClient, cam: str) -> None:
    # The simulator's 160 degree OpenCV fisheye camera, as a points file (format 2).
    import json

    from calib.targets.pointsfile import points_file
    from tests.support.lenses import wide_views

    wide, views = wide_views(160.0, seed=5)
    pf = points_file(wide.image_size, wide.object_points, [(v.name, v.image_points) for v in views])
    r = client.post(
        f"/cameras/{cam}/calibrations",
        files={"points": ("wide.json", json.dumps(pf.to_dict()).encode(), "application/json")},
        data={"model": "piecewise-theta"},
    )
    assert r.status_code == 202, r.text
    job = wait_job(client.get, r.json()["calibration_id"])
    assert job["status"] == "succeeded", job["error"]
    ref = calibrate(views, wide.image_size, "piecewise-theta")  # the library on the same corners
    profile = client.get(f"/cameras/{cam}/profile").json()
    assert profile["model"] == "piecewise-theta"
    assert profile["options"]["theta2"] == pytest.approx(ref.model.options["theta2"], rel=1e-12)
    assert job["result"]["rms"] == pytest.approx(ref.rms, rel=1e-9)  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("form", "upload", "status", "code", "words"),
    [
        ({}, "none", 422, "invalid_input", ["exactly one"]),
        ({"pattern": "9by6"}, "boards", 422, "invalid_input", ["9x6"]),
        ({"pattern": "1x6"}, "boards", 422, "invalid_input", ["2x2"]),
        ({"square_size": "0"}, "boards", 422, "invalid_input", ["square_size"]),
        ({"square_size": "-2"}, "boards", 422, "invalid_input", ["square_size"]),
        ({"square_size": "nan"}, "boards", 422, "invalid_input", ["square_size"]),
        ({"model": "fisheye"}, "boards", 422, "invalid_input", ["fisheye", "piecewise"]),
        ({"segments": "0"}, "boards", 422, "invalid_input", ["segments"]),
        ({"pattern": None}, "boards", 422, "invalid_input", ["pattern"]),
        ({}, "not-image", 422, "invalid_input", ["notes.txt"]),
        ({}, "empty", 422, "invalid_input", ["empty"]),
        ({}, "truncated", 422, "invalid_input", ["cut.png"]),
        ({}, "mixed", 422, "invalid_input", ["different sizes"]),
        ({}, "bomb", 413, "too_large", ["bomb.png", "100000x100000"]),
        ({}, "too-many", 413, "too_large", ["limit of 4"]),
        ({}, "both", 422, "invalid_input", ["exactly one"]),
        ({"inputs_from": "0" * 32}, "none", 404, "not_found", ["0" * 32]),
        ({}, "points-mismatch", 422, "invalid_input", []),
        ({}, "points-nan", 422, "invalid_input", []),
        ({}, "points-garbage", 422, "invalid_input", []),
    ],
)
def test_bad_calibration_requests(
    tmp_path: Path,
    board_images: list[tuple[str, bytes]],
    form: dict[str, Any],
    upload: str,
    status: int,
    code: str,
    words: list[str],
) -> None:

    good = board_images[:5]
    cut = good[0][1][: len(good[0][1]) // 2]
    uploads: dict[str, list[tuple[str, tuple[str, bytes, str]]]] = {
        "none": [],
        "boards": files(good),
        "not-image": [("images", ("notes.txt", b"hello there", "text/plain"))],
        "empty": [("images", ("zero.png", b"", "image/png"))],
        "truncated": [*files(good[:2]), ("images", ("cut.png", cut, "image/png"))],
        "mixed": [
            *files(good[:2]),
            ("images", ("small.png", png(np.zeros((100, 120), np.uint8)), "image/png")),
        ],
        "bomb": [("images", ("bomb.png", png_header(100000, 100000), "image/png"))],
        "too-many": files(good),
        "both": [*files(good[:1]), ("points", ("p.json", b"{}", "application/json"))],
        "points-mismatch": [
            (
                "points",
                (
                    "p.json",
                    b'{"image_size": [640, 480], "object_points": [[0, 0], [1, 0]], "views": [{"name": "a", "image_points": [[1, 2]]}]}',
                    "application/json",
                ),
            )
        ],
        "points-nan": [
            (
                "points",
                (
                    "p.json",
                    b'{"image_size": [640, 480], "object_points": [[0, 0]], "views": [{"name": "a", "image_points": [[NaN, 2]]}]}',
                    "application/json",
                ),
            )
        ],
        "points-garbage": [("points", ("p.json", b"\x00\x01 not json", "application/json"))],
    }
    data = {k: v for k, v in {**FORM, **form}.items() if v is not None}
    with TestClient(create_app(make_settings(tmp_path, max_images=4))) as client:
        client.post("/cameras", json={"id": CAM})
        before = snapshot(store_of(client))
        r = client.post(f"/cameras/{CAM}/calibrations", files=uploads[upload] or None, data=data)
        assert_error(r, status, code, *words)
        assert snapshot(store_of(client)) == before


def test_unknown_camera_and_calibration(
    client: TestClient, board_images: list[tuple[str, bytes]]
) -> None:
    assert_error(
        client.post("/cameras/nope/calibrations", files=files(board_images[:1]), data=FORM),
        404,
        "not_found",
        "nope",
    )
    assert_error(client.get("/calibrations/" + "a" * 32), 404, "not_found")
    assert_error(client.get("/calibrations/../etc"), 404, "not_found")
    assert_error(client.get("/calibrations/xyz"), 422, "invalid_input")
    assert_error(client.post("/calibrations/" + "a" * 32 + "/retry"), 404, "not_found")


class FlakyStore(Store):
    """A store whose progress writes fail, as while the database is down."""

    def set_progress(self, *args: Any, **kwargs: Any) -> None:
        raise OperationalError("UPDATE calibrations", {}, Exception("server closed the connection"))


def test_a_job_survives_progress_writes_failing(
    settings: Settings, board_images: list[tuple[str, bytes]]
) -> None:
    store = with_camera(FlakyStore(settings.url))
    claim = claim_board_job(store, board_images)
    assert run_calibration(store, claim) == "succeeded"  # in this process, no worker
    assert store.get_job(claim.cid).profile_version == 1
    store.close()


@contextmanager
def running_job(
    tmp_path: Path, board_images: list[tuple[str, bytes]], **settings: Any
) -> Iterator[tuple[Store, JobRunner, str, int]]:
    """A runner of this process running a calibration of every model in its worker; the
    worker is frozen (SIGSTOP) so that the job surely runs until the test acts."""
    config = make_settings(tmp_path, **settings)
    store = with_camera(Store(config.url))
    runner = JobRunner(store, config)
    runner.start()
    worker = 0
    try:
        cid = queue_board_job(store, board_images, model="all")
        runner.wake()
        wait_for(lambda: store.get_job(cid).status == "running", 60, "the job to run")
        (worker,) = wait_for(lambda: job_workers(os.getpid()), 60, "its worker")
        os.kill(worker, signal.SIGSTOP)
        yield store, runner, cid, worker
    finally:
        if alive(worker):
            os.kill(worker, signal.SIGCONT)
        runner.stop()
        store.close()


def test_a_failure_not_recorded_while_the_database_is_down_is_recorded_later(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    """A job's worker dies while the database is down: the failure is recorded at a later
    heartbeat, not lost (the worker is SIGKILLed; the store's first fail raises)."""
    settings = {"heartbeat_seconds": 0.1, "job_lease_seconds": 60}
    with running_job(tmp_path, board_images, **settings) as (store, _, cid, worker):
        real_fail = store.fail
        calls = []
        refused = threading.Event()
        # the heartbeat thread's retry waits for this, so "not recorded yet" is read
        # before the retry can record it (no race with the 0.1 s heartbeat)
        checked = threading.Event()

        def down(claim: Claim, reason: str, result: Any = None) -> bool:
            calls.append(claim)
            if len(calls) == 1:
                refused.set()
                raise OperationalError("UPDATE calibrations", {}, Exception("connection refused"))
            assert checked.wait(30), "the test did not read the status"
            return real_fail(claim, reason, result)

        store.fail = down  # type: ignore[method-assign]
        os.kill(worker, signal.SIGKILL)
        assert refused.wait(60), "the runner did not try to record the worker's death"
        assert store.get_job(cid).status == "running"  # not recorded yet
        checked.set()
        done = wait_for(lambda: store.get_job(cid).status == "failed", 10, "the retry")
        assert done and "worker process died" in (store.get_job(cid).error or "")


def test_stop_puts_the_running_job_back_in_the_queue(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    """A server stopping (SIGTERM) ends its workers and requeues their jobs, for another
    server or itself restarted: an interruption is not a failure."""
    with running_job(tmp_path, board_images) as (store, runner, cid, worker):
        runner.stop()
        assert not alive(worker)
        job = store.get_job(cid)
        assert (job.status, job.stage, job.error, job.attempts) == (
            "queued",
            RELEASED_STAGE,
            None,
            1,
        )
        with store.engine.connect() as conn:  # unregistered
            assert conn.execute(select(ServerRow)).all() == []


def test_a_worker_that_dies_fails_its_job_and_the_next_job_runs(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    with running_job(tmp_path, board_images) as (store, runner, cid, worker):
        os.kill(worker, signal.SIGKILL)
        wait_for(lambda: store.get_job(cid).status == "failed", 30, "the job to fail")
        assert store.get_job(cid).error == "the worker process died (exit code -9)"
        after = queue_board_job(store, board_images)
        runner.wake()
        wait_for(lambda: store.get_job(after).status == "succeeded", 120, "the next job")
        assert store.get_job(after).profile_version == 1
