"""Helpers of the job tests against real servers: long calibrations, their workers, faults.

A calibration of every model on the six rendered boards is seconds of work;
its job worker (a process below the server) can be found, frozen with SIGSTOP
so that the job surely runs until the test acts, or killed; a server can be
SIGKILLed with everything below it.
"""

from __future__ import annotations

import os
import signal
from typing import Any

import httpx

from tests.support.procs import alive, command_line, descendants
from tests.support.server import Server, wait_for
from tests.support.service import FORM, files, wait_job


def env_for(db_url: str, job_workers: int = 1, **settings: Any) -> dict[str, str]:
    """The environment of a server on ``db_url`` with a short heartbeat, lease and poll."""
    values = {
        "database_url": db_url,
        "job_workers": job_workers,
        "heartbeat_seconds": 0.5,
        "job_lease_seconds": 2.0,
        "job_poll_seconds": 0.2,
        **settings,
    }
    return {f"UNDISTORT_{k.upper()}": str(v) for k, v in values.items()}


def kill_server(server: Server) -> None:
    """SIGKILL the server and wait until every process below it has gone too (HTTP
    workers and job workers poll their parent); whatever is left after that is killed
    and fails the test."""
    below = descendants(server.proc.pid)
    os.kill(server.proc.pid, signal.SIGKILL)
    server.proc.wait(10)
    try:
        wait_for(lambda: not any(alive(p) for p in below), 30, "its processes to exit")
    finally:
        for pid in below:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def calibrate_every_model(
    http: httpx.Client, camera: str, images: list[tuple[str, bytes]], create: bool = True
) -> str:
    """Queue a calibration of every model of ``camera`` (created first unless ``create`` is
    False); seconds of work; its id."""
    if create:
        assert http.post("/cameras", json={"id": camera}).status_code == 201
    r = http.post(
        f"/cameras/{camera}/calibrations", files=files(images), data={**FORM, "model": "all"}
    )
    assert r.status_code == 202, r.text
    return str(r.json()["calibration_id"])


def wait_detected(http: httpx.Client, cid: str, images: int) -> None:
    """Until the running job has detected ``images`` images (failing if it ended first)."""

    def detected() -> bool:
        job = http.get(f"/calibrations/{cid}").json()
        assert job["status"] in ("queued", "running"), job  # not over before the fault
        return bool(job["progress"]["images_done"] >= images)

    wait_for(detected, 120, f"the job to detect {images} images", 0.05)


def retry_to_success(http: httpx.Client, cid: str) -> dict[str, Any]:
    assert http.post(f"/calibrations/{cid}/retry").status_code == 202
    done = wait_job(http.get, cid, timeout=600)
    assert done["status"] == "succeeded", done["error"]
    return done


def job_workers(pid: int) -> list[int]:
    """The calibration worker processes (spawned by multiprocessing) below process ``pid``."""
    return [p for p in descendants(pid) if "spawn_main" in command_line(p) and alive(p)]


def freeze_running_job(http: httpx.Client, server_pid: int, cid: str) -> int:
    """Wait until ``cid`` runs, then SIGSTOP the server's one busy worker; its pid.

    With one job worker per server there is one worker once the job runs.
    """
    wait_job(http.get, cid, "running")
    (worker,) = wait_for(lambda: job_workers(server_pid), 60, "the job's worker")
    os.kill(worker, signal.SIGSTOP)
    return int(worker)


def wait_succeeded(http: httpx.Client, cid: str, attempts: int, version: int) -> dict[str, Any]:
    """Until the job has ended; it must have succeeded on start ``attempts`` with profile
    ``version``. Its body."""
    done = wait_job(http.get, cid, timeout=600)
    got = (done["status"], done["attempts"], done["profile_version"])
    assert got == ("succeeded", attempts, version), (got, done["error"])
    return done


def assert_one_version_by(http: httpx.Client, camera: str, cid: str) -> None:
    """The camera has exactly one profile version, made by calibration ``cid`` (so a job
    run twice over stored one profile, not two)."""
    versions = http.get(f"/cameras/{camera}/profile/versions").json()
    assert [(v["version"], v["calibration_id"]) for v in versions] == [(1, cid)]
