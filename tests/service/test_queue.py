"""The job queue against real servers: cancel, camera delete, the time limit, queue and
per-job bounds, SIGTERM with a deleted camera's job running, a replica taking over the
job of a SIGKILLed one after its lease, and the bound on attempts.

Each runs ``undistort serve`` processes (tests.support.server) with a short heartbeat,
lease and poll (tests.support.jobs.env_for). A job that must surely be running when the
test acts has its worker frozen with SIGSTOP (tests.support.jobs.freeze_running_job).
"""

from __future__ import annotations

import json
import os
import signal
import time
from contextlib import closing
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from sqlalchemy import select

from service.db import ServerRow
from service.records import RELEASED_STAGE, TAKEN_OVER_STAGE
from service.settings import Settings
from service.store import Store
from tests.support.jobs import (
    assert_one_version_by,
    calibrate_every_model,
    env_for,
    freeze_running_job,
    job_workers,
    kill_server,
    retry_to_success,
    wait_detected,
    wait_succeeded,
)
from tests.support.procs import alive
from tests.support.server import serving, start_server, wait_for
from tests.support.service import FORM, assert_error, files, wait_job


def test_cancel_and_camera_delete_stop_running_jobs(
    tmp_path: Path, db_url: str, board_images: list[tuple[str, bytes]]
) -> None:
    with serving(tmp_path, env_for(db_url)) as server, server.client() as http:
        cid = calibrate_every_model(http, "cancel-cam", board_images)
        worker = freeze_running_job(http, server.proc.pid, cid)
        r = http.post(f"/calibrations/{cid}/cancel")
        assert r.status_code == 200, r.text
        assert (r.json()["status"], r.json()["error"]) == ("cancelled", "cancelled by request")
        wait_for(lambda: not alive(worker), 30, "the cancelled job's worker to end")
        assert http.get(f"/calibrations/{cid}").json()["status"] == "cancelled"
        assert_error(http.post(f"/calibrations/{cid}/cancel"), 409, "conflict", "cancelled")
        assert_error(http.post(f"/calibrations/{'0' * 32}/cancel"), 404, "not_found")
        # "stopped" is counted by the dispatcher just after it has killed the worker
        wait_for(
            lambda: (
                'undistort_calibration_jobs_total{event="stopped"} 1.0' in http.get("/metrics").text
            ),
            30,
            "the stopped worker counted",
        )
        assert (
            'undistort_calibration_jobs_total{event="cancelled"} 1.0' in http.get("/metrics").text
        )

        doomed = calibrate_every_model(http, "delete-cam", board_images)
        worker = freeze_running_job(http, server.proc.pid, doomed)
        assert http.delete("/cameras/delete-cam").status_code == 204
        wait_for(lambda: not alive(worker), 30, "the deleted camera's job's worker to end")
        assert_error(http.get(f"/calibrations/{doomed}"), 404, "not_found")

        # the worker is free again: the cancelled job, retried, runs to the end
        done = retry_to_success(http, cid)
        assert (done["attempts"], done["profile_version"]) == (2, 1)
        assert_one_version_by(http, "cancel-cam", cid)


def test_a_job_over_its_time_limit_is_stopped_and_fails(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    url = f"sqlite:///{tmp_path / 'store.sqlite3'}"
    with serving(tmp_path, env_for(url, job_timeout_seconds=3)) as server, server.client() as http:
        cid = calibrate_every_model(http, "slow-cam", board_images)
        worker = freeze_running_job(http, server.proc.pid, cid)  # surely over 3 s now
        done = wait_job(http.get, cid, timeout=60)
        assert done["status"] == "failed"
        assert "timed out" in done["error"] and "limit of 3 s" in done["error"]
        assert "UNDISTORT_JOB_TIMEOUT_SECONDS" in done["error"]
        assert not alive(worker)
        assert http.get("/cameras/slow-cam").json()["versions"] == 0


def points_file(views: int, points: int) -> bytes:
    """A points file of ``views`` views of ``points`` points (well formed; never fitted)."""
    grid = [[float(i % 9), float(i // 9)] for i in range(points)]
    return json.dumps(
        {
            "image_size": [640, 480],
            "object_points": grid,
            "views": [
                {"name": f"v{k}", "image_points": [[10 * x + k, 10 * y + k] for x, y in grid]}
                for k in range(views)
            ],
        }
    ).encode()


def test_queue_and_per_job_bounds(tmp_path: Path, board_images: list[tuple[str, bytes]]) -> None:
    """A camera's live jobs answer 429, a full queue 503, both with Retry-After; a job over
    its pixel or point bound 413; nothing refused is stored."""
    env = env_for(
        f"sqlite:///{tmp_path / 'store.sqlite3'}",
        max_jobs_per_camera=2,
        max_queued_jobs=2,
        job_retry_after_seconds=11,
        max_job_pixels=5 * 640 * 480,
        max_points=300,
    )
    server = start_server(tmp_path, env)
    five = board_images[:5]  # 5 images of 640x480: just within the pixel bound
    try:
        with server.client() as http:
            running = calibrate_every_model(http, "a", five)
            freeze_running_job(http, server.proc.pid, running)  # it stays running
            queued = calibrate_every_model(http, "a", five, create=False)
            r = http.post("/cameras/a/calibrations", files=files(five), data=FORM)
            assert_error(r, 429, "too_many_jobs", "UNDISTORT_MAX_JOBS_PER_CAMERA", "is 2")
            assert r.headers["retry-after"] == "11"
            calibrate_every_model(http, "b", five)  # the second queued job: the queue is full
            assert http.post("/cameras", json={"id": "c"}).status_code == 201
            r = http.post("/cameras/c/calibrations", files=files(five), data=FORM)
            assert_error(r, 503, "queue_full", "UNDISTORT_MAX_QUEUED_JOBS", "2 jobs queued")
            assert r.headers["retry-after"] == "11"
            assert "\nundistort_calibration_jobs_queued 2.0\n" in http.get("/metrics").text
            # per-job bounds, checked before the queue's
            r = http.post("/cameras/c/calibrations", files=files(board_images), data=FORM)
            assert_error(r, 413, "too_large", "UNDISTORT_MAX_JOB_PIXELS", "view5.png")
            points = {"points": ("p.json", points_file(6, 54), "application/json")}
            r = http.post("/cameras/c/calibrations", files=points, data={"model": "r2r4"})
            assert_error(r, 413, "too_large", "324 image points", "UNDISTORT_MAX_POINTS")
            assert http.get("/cameras/c/calibrations").json() == []
            # a cancelled job frees its place in the queue
            assert http.post(f"/calibrations/{queued}/cancel").status_code == 200
            points = {"points": ("p.json", points_file(5, 54), "application/json")}
            r = http.post("/cameras/c/calibrations", files=points, data={"model": "r2r4"})
            assert r.status_code == 202, r.text
    finally:
        server.stop()


def stored_servers(store: Store) -> list[Any]:
    with store.engine.connect() as conn:
        return list(conn.execute(select(ServerRow)).all())


def test_sigterm_with_a_deleted_cameras_job_running_requeues_the_others(
    tmp_path: Path, db_url: str, board_images: list[tuple[str, bytes]]
) -> None:
    """Found by the adversarial test: shutdown stopped marking jobs at the first one
    whose camera had been deleted. Now one statement puts back whatever still runs."""
    with serving(tmp_path / "first", env_for(db_url, job_workers=2)) as server:
        with server.client() as http:
            doomed = calibrate_every_model(http, "gone-cam", board_images)
            kept = calibrate_every_model(http, "kept-cam", board_images)
            for cid in (doomed, kept):
                wait_job(http.get, cid, "running")
            workers = wait_for(
                lambda: (w := job_workers(server.proc.pid)) and len(w) == 2 and w, 60, "2 workers"
            )
            for pid in workers:
                os.kill(pid, signal.SIGSTOP)  # both surely still running at SIGTERM
            assert http.delete("/cameras/gone-cam").status_code == 204
        server.proc.send_signal(signal.SIGTERM)
        assert server.proc.wait(60) in (0, -signal.SIGTERM, 143)
    with closing(Store(db_url)) as store:
        job = store.get_job(kept)
        assert (job.status, job.stage, job.server_id) == ("queued", RELEASED_STAGE, None)
        assert stored_servers(store) == []  # it unregistered, too
    with serving(tmp_path / "second", env_for(db_url)) as second, second.client() as http:
        wait_succeeded(http, kept, attempts=2, version=1)


@pytest.mark.postgres
def test_a_replica_takes_over_the_job_of_a_sigkilled_one(
    tmp_path: Path, pg_url: str, board_images: list[tuple[str, bytes]]
) -> None:
    """Two replicas on one PostgreSQL schema, named as on two hosts (so only the lease
    tells one that the other died): SIGKILL the one running the job; the other takes it
    over once the lease (2 s) has expired, and the job succeeds, once."""
    lease = 2.0
    a = start_server(tmp_path / "a", env_for(pg_url, instance_name="host-a"))
    b = start_server(tmp_path / "b", env_for(pg_url, instance_name="host-b"))
    try:
        with a.client() as http:
            cid = calibrate_every_model(http, "shared", board_images)
            wait_detected(http, cid, 1)
        owner, other = (a, b) if job_workers(a.proc.pid) else (b, a)
        assert job_workers(owner.proc.pid) and not job_workers(other.proc.pid)
        with other.client() as http:
            assert http.get(f"/calibrations/{cid}").json()["attempts"] == 1
            killed = time.monotonic()
            kill_server(owner)  # returns once its worker has noticed and ended too
            job = wait_for(
                lambda: (j := http.get(f"/calibrations/{cid}").json())["attempts"] == 2 and j,
                60,
                "the other replica to take the job over",
                0.05,
            )
            taken_over = time.monotonic() - killed
            assert job["status"] in ("queued", "running", "succeeded")
            if job["status"] == "queued":
                assert job["progress"]["stage"] == TAKEN_OVER_STAGE
            # not before the lease ran out (it was renewed at most a heartbeat before the kill)
            assert taken_over >= lease - 0.5 - 0.1, taken_over
            wait_succeeded(http, cid, attempts=2, version=1)
            assert_one_version_by(http, "shared", cid)
    finally:
        a.stop()
        b.stop()


def test_a_job_whose_servers_keep_dying_fails_after_the_last_attempt_until_retried(
    tmp_path: Path, db_url: str, board_images: list[tuple[str, bytes]]
) -> None:
    env = env_for(db_url, job_max_attempts=2)
    cid = ""
    for attempt in (1, 2):
        with serving(tmp_path / str(attempt), env) as server:
            with server.client() as http:
                if attempt == 1:
                    cid = calibrate_every_model(http, "doomed", board_images)
                job = wait_job(http.get, cid, "running", timeout=60)
                assert job["attempts"] == attempt
                wait_detected(http, cid, 1)
            kill_server(server)
    with serving(tmp_path / "last", env) as last:
        with last.client() as http:
            done = wait_job(http.get, cid, timeout=60)
            assert (done["status"], done["attempts"], done["profile_version"]) == (
                "failed",
                2,
                None,
            )
            assert "gave up after 2 attempts" in done["error"]
            assert "UNDISTORT_JOB_MAX_ATTEMPTS=2" in done["error"]
            assert http.get("/cameras/doomed").json()["versions"] == 0
            # Retried by hand, the job has two starts of its own again: its
            # server dying once more hands it over, it does not fail it.
            assert http.post(f"/calibrations/{cid}/retry").status_code == 202
            job = wait_job(http.get, cid, "running", timeout=60)
            assert job["attempts"] == 3
            wait_detected(http, cid, 1)
        kill_server(last)
    with serving(tmp_path / "after", env) as after, after.client() as http:
        wait_succeeded(http, cid, attempts=4, version=1)


def test_a_lease_shorter_than_two_heartbeats_is_refused() -> None:
    """A lease the heartbeat cannot renew in time would hand running jobs to other
    servers while they run: the settings refuse it, naming both."""
    with pytest.raises(ValidationError, match=r"job_lease_seconds .* heartbeat_seconds"):
        Settings(heartbeat_seconds=5.0, job_lease_seconds=9.0)
    assert Settings(heartbeat_seconds=5.0, job_lease_seconds=10.0).job_lease_seconds == 10.0
