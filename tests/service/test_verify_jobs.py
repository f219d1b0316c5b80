"""Verifications too large to answer at once: queued as jobs, run by real worker processes.

``POST /cameras/{id}/verify`` with more than ``verify_sync_max_images`` images (or
views), or more than ``verify_sync_max_pixels`` pixels, answers 202 and a Location;
the job runs in a worker process of the app's JobRunner (the one queue of the
calibrations). References are the library's own check (calib.targets.views.detect_images
and calib.checks.verify in this process) on the same images or points, and a principal point
shifted by a known 20 px in rendered images (calib.simulate) for a drift.
"""

from __future__ import annotations

import dataclasses
import os
import signal
from functools import cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from calib.checks.verify import Verification, verify, verify_detections
from calib.simulate import chessboard_camera, render_chessboards
from calib.targets import ChessboardTarget, decode_image, detect_images
from calib.targets.pointsfile import points_file
from service.main import create_app
from service.migrations import upgrade
from service.options import VerificationOptions
from service.records import VERIFICATION, Upload
from service.store import Store
from tests.support import boards
from tests.support.jobs import calibrate_every_model, env_for, freeze_running_job, job_workers
from tests.support.procs import alive
from tests.support.server import start_server, wait_for
from tests.support.service import (
    CAM,
    FORM,
    assert_error,
    files,
    make_settings,
    snapshot,
    store_of,
    wait_job,
)

BOARD = ChessboardTarget(boards.PATTERN, boards.SQUARE)
#: The principal point shift of the drifted camera, px (3 % of the 640 px width).
SHIFT_PX = 20.0
#: A threshold between the undrifted boards' RMS (about 0.04 px: the renderer's corner
#: noise) and the drifted ones' (about 0.2 px: the lens's distortion centred 20 px off).
THRESHOLD = "0.1"


def reference(images: list[tuple[str, bytes]], max_rms_px: float) -> Verification:
    """The check calib computes in this process on the same images and the true profile."""
    decoded = [(name, decode_image(data, name)) for name, data in images]
    return verify_detections(
        boards.true_profile(), detect_images(decoded, BOARD), BOARD, max_rms_px
    )


@cache
def drifted_pngs() -> tuple[tuple[str, bytes], ...]:
    """The six board poses photographed by the camera with its principal point moved."""
    cam = boards.camera()
    K = cam.intrinsics
    moved = dataclasses.replace(K, u0=K.u0 + SHIFT_PX)
    moved_cam = dataclasses.replace(cam, intrinsics=moved)
    images = render_chessboards(moved_cam, boards.PATTERN, boards.SQUARE)
    return tuple(
        (f"drift{k}.png", cv2.imencode(".png", im)[1].tobytes()) for k, im in enumerate(images)
    )


def post_points(client: TestClient, doc: bytes) -> Any:
    return client.post(
        f"/cameras/{CAM}/verify", files={"points": ("p.json", doc, "application/json")}
    )


def submit(client: TestClient, images: list[tuple[str, bytes]], **form: str) -> Any:
    return client.post(f"/cameras/{CAM}/verify", files=files(images), data={**FORM, **form})


def accepted(r: Any) -> dict[str, Any]:
    """The 202 of a queued verification: its job JSON, and where to poll it."""
    assert r.status_code == 202, r.text
    body = dict(r.json())
    assert body["status"] == "queued" and body["verification"] is None
    assert r.headers["location"] == f"/cameras/{body['camera_id']}/verifications/{body['id']}"
    return body


def assert_same_check(body: dict[str, Any], ref: Verification) -> None:
    """A stored check's body against calib's result (the same arithmetic: float round-off)."""
    assert body["verdict"] == ref.verdict and body["max_rms_px"] == ref.max_rms_px
    assert body["rms"] == pytest.approx(ref.rms, rel=1e-9)
    assert body["per_view_rms"] == pytest.approx({v.name: v.rms for v in ref.views}, rel=1e-9)
    worst = ref.worst
    assert (body["worst"]["view"], body["worst"]["index"]) == (worst.name, worst.worst_index)
    assert body["worst"]["px"] == pytest.approx(worst.worst_px, rel=1e-9)


def test_a_large_verification_runs_as_a_job_with_the_libraries_result(
    client: TestClient, camera: str, board_images: list[tuple[str, bytes]]
) -> None:
    assert len(board_images) == 6  # one over verify_sync_max_images (5)
    job = accepted(submit(client, board_images))
    assert (job["profile_version"], job["input_kind"], job["progress"]["images_total"]) == (
        1,
        "images",
        6,
    )
    done = wait_job(client.get, f"/cameras/{CAM}/verifications/{job['id']}")
    assert (done["status"], done["attempts"], done["error"]) == ("succeeded", 1, None)
    assert done["progress"]["fraction"] == 1.0
    check = done["verification"]
    assert check["id"] == job["id"] and check["input_kind"] == "images"
    assert_same_check(check, reference(board_images, 1.0))
    # stored as a synchronous check is: listed, counted, on the camera's page
    sync = submit(client, board_images[:2])
    assert sync.status_code == 201, sync.text
    listed = client.get(f"/cameras/{CAM}/verifications").json()
    assert [v["id"] for v in listed] == [sync.json()["id"], job["id"]]
    assert listed[1] == check
    # the job's verdict is counted when the dispatcher collects the worker's outcome,
    # which may come a poll after its row reads succeeded
    wait_for(
        lambda: 'undistort_verifications_total{verdict="pass"} 2.0' in client.get("/metrics").text,
        30,
        "both checks counted in the metrics",
    )
    assert f'id="check-{job["id"]}"' in client.get(f"/ui/cameras/{CAM}").text
    # a synchronous one reads the same way, without a job
    one = client.get(f"/cameras/{CAM}/verifications/{sync.json()['id']}").json()
    assert (one["status"], one["progress"], one["verification"]) == ("succeeded", None, sync.json())
    # it is not a calibration; its uploads are not kept once it is done
    assert_error(client.get(f"/calibrations/{job['id']}"), 404, "not_found")
    assert client.get(f"/cameras/{CAM}/calibrations").json() == []
    tables = snapshot(store_of(client))
    assert tables["calibration_inputs"] == [] and tables["blobs"] == []


def test_a_known_drift_fails_through_the_job(
    client: TestClient, camera: str, board_images: list[tuple[str, bytes]]
) -> None:
    drifted = list(drifted_pngs())
    jobs = [
        accepted(submit(client, imgs, max_rms_px=THRESHOLD)) for imgs in (board_images, drifted)
    ]
    same, moved = (
        wait_job(client.get, f"/cameras/{CAM}/verifications/{j['id']}")["verification"]
        for j in jobs
    )
    assert_same_check(same, reference(board_images, float(THRESHOLD)))
    assert_same_check(moved, reference(drifted, float(THRESHOLD)))
    assert (same["verdict"], moved["verdict"]) == ("pass", "fail")
    assert moved["rms"] > 3 * same["rms"]  # the drift, not the noise, fails it


def test_a_points_file_of_many_views_is_a_job(client: TestClient, camera: str) -> None:
    cam = chessboard_camera(boards.LENS_TRUE, boards.PATTERN, boards.SQUARE, views=8)
    views = cam.views(0.2, np.random.default_rng(5))
    doc = points_file(cam.image_size, cam.object_points, [(v.name, v.image_points) for v in views])
    r = post_points(client, doc.to_json().encode())
    job = accepted(r)
    assert job["input_kind"] == "points"
    done = wait_job(client.get, r.headers["location"])
    assert done["status"] == "succeeded", done["error"]
    assert_same_check(done["verification"], verify(boards.true_profile(), views, cam.image_size))


def test_the_pixel_budget_and_the_bounds(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    """Past the pixel budget of a synchronous check a small one is queued too; past the
    per-job bounds (images, pixels, points) it is 413 naming the limit; nothing stored."""
    settings = make_settings(
        tmp_path,
        verify_sync_max_pixels=2 * 640 * 480,
        verify_max_images=8,
        max_job_pixels=7 * 640 * 480,
        max_points=7 * 54,
    )
    with TestClient(create_app(settings)) as client:
        client.post("/cameras", json={"id": CAM})
        client.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json())
        assert submit(client, board_images[:2]).status_code == 201  # within the budget
        job = accepted(submit(client, board_images[:3]))  # 3 images: over it
        done = wait_job(client.get, f"/cameras/{CAM}/verifications/{job['id']}")
        assert_same_check(done["verification"], reference(board_images[:3], 1.0))
        before = snapshot(store_of(client))
        nine = (board_images * 2)[:9]
        assert_error(
            submit(client, nine),
            413,
            "too_large",
            "9 images",
            "limit of 8",
            "UNDISTORT_VERIFY_MAX_IMAGES",
        )
        eight = [(f"{i}-{n}", d) for i, (n, d) in enumerate((board_images * 2)[:8])]
        assert_error(submit(client, eight), 413, "too_large", "UNDISTORT_MAX_JOB_PIXELS")
        cam = chessboard_camera(boards.LENS_TRUE, boards.PATTERN, boards.SQUARE, views=9)
        views = [(v.name, v.image_points) for v in cam.views()]
        nine_views = points_file(cam.image_size, cam.object_points, views)
        r = post_points(client, nine_views.to_json().encode())
        assert_error(r, 413, "too_large", "9 views", "limit of 8", "UNDISTORT_VERIFY_MAX_IMAGES")
        eight_views = points_file(cam.image_size, cam.object_points, views[:8])
        r = post_points(client, eight_views.to_json().encode())
        assert_error(r, 413, "too_large", "432 image points", "UNDISTORT_MAX_POINTS")
        assert snapshot(store_of(client)) == before


def freeze_worker(client: TestClient, cid: str) -> int:
    """Wait until calibration ``cid`` runs in this process's one job worker; SIGSTOP it."""
    wait_for(
        lambda: client.get(f"/calibrations/{cid}").json()["status"] == "running", 60, "the job"
    )
    (worker,) = wait_for(lambda: job_workers(os.getpid()), 60, "its worker")
    os.kill(worker, signal.SIGSTOP)
    return int(worker)


def test_queue_bounds_cancel_and_retry(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    """A queued verification counts against the camera's live jobs (429) and the queue (503)
    as a calibration does; so does a small one while every worker slot is busy (it becomes a
    job). It can be cancelled and retried."""
    settings = make_settings(
        tmp_path, max_jobs_per_camera=2, max_queued_jobs=1, job_retry_after_seconds=7
    )
    worker = 0
    with TestClient(create_app(settings)) as client:
        try:
            for camera in (CAM, "other"):
                client.post("/cameras", json={"id": camera})
                client.put(f"/cameras/{camera}/profile", content=boards.true_profile().to_json())
            r = client.post(
                f"/cameras/{CAM}/calibrations",
                files=files(board_images),
                data={**FORM, "model": "all"},
            )
            worker = freeze_worker(client, r.json()["calibration_id"])  # it stays running
            queued = accepted(submit(client, board_images))
            r = submit(client, board_images)
            assert_error(r, 429, "too_many_jobs", "UNDISTORT_MAX_JOBS_PER_CAMERA", "is 2")
            assert r.headers["retry-after"] == "7"
            r = client.post("/cameras/other/verify", files=files(board_images), data=FORM)
            assert_error(r, 503, "queue_full", "UNDISTORT_MAX_QUEUED_JOBS")
            assert r.headers["retry-after"] == "7"
            # every worker slot is busy (the frozen calibration holds the only one), so a
            # small check is queued as a job too, and bounded as one
            r = submit(client, board_images[:2])
            assert_error(r, 429, "too_many_jobs", "UNDISTORT_MAX_JOBS_PER_CAMERA")
            location = f"/cameras/{CAM}/verifications/{queued['id']}"
            cancelled = client.post(f"{location}/cancel")
            assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
            assert_error(client.post(f"{location}/cancel"), 409, "conflict", "cancelled")
            assert_error(client.post(f"/calibrations/{queued['id']}/retry"), 404, "not_found")
            assert_error(
                client.post(f"/cameras/other/verifications/{queued['id']}/retry"), 404, "not_found"
            )
            assert client.post(f"{location}/retry").json()["status"] == "queued"
            os.kill(worker, signal.SIGKILL)  # the calibration fails; the verification runs
            done = wait_job(client.get, location)
            assert (done["status"], done["verification"]["verdict"]) == ("succeeded", "pass")
        finally:
            if alive(worker):
                os.kill(worker, signal.SIGKILL)


def test_a_dead_servers_verification_is_taken_over_from_stored_inputs(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    """A server that claimed a verification job and died running it: the next server's
    start-up puts it back in the queue and runs it from the stored images."""
    settings = make_settings(tmp_path)
    dead = Store(settings.url)
    upgrade(dead.engine)
    dead.create_camera(CAM)
    dead.add_profile_version(CAM, boards.true_profile().to_json(), "import")
    gone = dead.register_server()
    options = {**BOARD.to_dict(), "max_rms_px": 1.0, "profile_version": 1}
    uploads = [Upload(n, b) for n, b in board_images]
    job = dead.create_job(CAM, VerificationOptions.from_dict(options), "images", uploads)
    claim = dead.claim_next(gone, lease_seconds=60)
    assert claim is not None and claim.kind == VERIFICATION
    dead.unregister_server(gone)
    dead.close()
    with TestClient(create_app(settings)) as client:
        done = wait_job(client.get, f"/cameras/{CAM}/verifications/{job.id}")
        assert (done["status"], done["attempts"]) == ("succeeded", 2), done["error"]
        assert_same_check(done["verification"], reference(board_images, 1.0))
        assert len(client.get(f"/cameras/{CAM}/verifications").json()) == 1  # stored once


def test_a_verification_whose_boards_are_not_found_fails_and_stores_no_check(
    client: TestClient, camera: str
) -> None:
    blank = cv2.imencode(".png", np.full((480, 640), 128, np.uint8))[1].tobytes()
    job = accepted(submit(client, [(f"blank{i}.png", blank) for i in range(6)]))
    done = wait_job(client.get, f"/cameras/{CAM}/verifications/{job['id']}")
    assert done["status"] == "failed" and "none of the images" in done["error"]
    assert done["verification"] is None
    assert client.get(f"/cameras/{CAM}/verifications").json() == []


def test_roles(tmp_path: Path, board_images: list[tuple[str, bytes]]) -> None:
    """Queuing, cancelling and retrying need the write role, as the synchronous check does;
    the state is a read."""
    settings = make_settings(tmp_path, write_tokens="writer", read_tokens="reader")
    writer, reader = ({"Authorization": f"Bearer {t}"} for t in ("writer", "reader"))
    with TestClient(create_app(settings)) as client:
        client.post("/cameras", json={"id": CAM}, headers=writer)
        client.put(
            f"/cameras/{CAM}/profile", content=boards.true_profile().to_json(), headers=writer
        )
        before = snapshot(store_of(client))
        url = f"/cameras/{CAM}/verify"
        for headers, status in (({}, 401), (reader, 403)):
            for n in (2, 6):  # answered at once, or queued
                r = client.post(url, files=files(board_images[:n]), data=FORM, headers=headers)
                assert r.status_code == status, r.text
        assert snapshot(store_of(client)) == before
        r = client.post(url, files=files(board_images), data=FORM, headers=writer)
        accepted(r)
        location = r.headers["location"]
        assert client.post(f"{location}/cancel", headers=reader).status_code == 403
        assert_error(client.get(location), 401, "unauthorized")
        done = wait_for(
            lambda: (
                (b := client.get(location, headers=reader).json())["status"] == "succeeded" and b
            ),
            120,
            "the job",
            0.1,
        )
        assert done["verification"]["verdict"] == "pass"


def test_a_queued_verification_outlives_its_sigkilled_server(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    """Real servers on one SQLite file: a verification queued behind a running calibration
    (its one worker frozen) is not lost when the server is SIGKILLed; the next server
    runs it from the uploads the request stored."""
    env = env_for(f"sqlite:///{tmp_path / 'store.sqlite3'}")
    first = start_server(tmp_path / "first", env)
    try:
        with first.client() as http:
            http.post("/cameras", json={"id": CAM})
            http.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json())
            cid = calibrate_every_model(http, CAM, board_images, create=False)
            worker = freeze_running_job(http, first.proc.pid, cid)
            r = http.post(f"/cameras/{CAM}/verify", files=files(board_images), data=FORM)
            job = accepted(r)
        os.kill(first.proc.pid, signal.SIGKILL)  # nothing of it records anything after this
        os.kill(worker, signal.SIGKILL)
        first.proc.wait(10)
    finally:
        first.stop()
    second = start_server(tmp_path / "second", env)
    try:
        with second.client() as http:
            done = wait_for(
                lambda: (
                    (b := http.get(r.headers["location"]).json())["status"] == "succeeded" and b
                ),
                120,
                "the second server to run the verification",
                0.1,
            )
            assert (done["id"], done["attempts"]) == (job["id"], 1)
            assert_same_check(done["verification"], reference(board_images, 1.0))
    finally:
        second.stop()


def test_a_small_verification_with_every_worker_slot_busy_is_queued_not_computed_inline(
    client: TestClient, camera: str, board_images: list[tuple[str, bytes]]
) -> None:
    """The synchronous checks share the server's job_workers slots with the jobs: with
    every slot taken (here by requests holding one, as concurrent checks would), a check
    of two images is queued (202) and runs as a job once a slot is free."""
    runner = client.app.state.jobs  # type: ignore[attr-defined]
    slots = runner.settings.job_workers
    held = [runner.inline_slot() for _ in range(slots)]
    assert all(slot.__enter__() for slot in held)  # every slot is now taken
    try:
        with runner.inline_slot() as free:
            assert not free
        job = accepted(submit(client, board_images[:2]))
        assert client.get(f"/cameras/{CAM}/verifications/{job['id']}").json()["status"] == (
            "queued"  # no slot for its worker either
        )
    finally:
        for slot in held:
            slot.__exit__(None, None, None)
    done = wait_job(client.get, f"/cameras/{CAM}/verifications/{job['id']}")
    assert_same_check(done["verification"], reference(board_images[:2], 1.0))
    assert submit(client, board_images[:2]).status_code == 201  # a free slot: at once
