"""Faults with real processes: a server SIGKILLed during a calibration, simultaneous
calibrations of one camera, and PostgreSQL restarted under load.

Each runs ``undistort serve`` (tests.support.server.start_server) on SQLite and on
the PostgreSQL of 127.0.0.1:5432 (a fresh schema per test); the restart test stops
and starts a private cluster of its own (tests.support.postgres), never the shared server. Beside test_server.py's
kill test this one kills with part of the images detected, on both backends, and checks the
stored inputs byte for byte and that no profile version exists until the retry.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.store import Store
from tests.support import boards
from tests.support.jobs import (
    assert_one_version_by,
    calibrate_every_model,
    env_for,
    kill_server,
    retry_to_success,
    wait_detected,
    wait_succeeded,
)
from tests.support.postgres import PrivateCluster, private_cluster
from tests.support.server import serving, start_server, wait_for
from tests.support.service import CAM, FORM, files, snapshot, wait_job


def test_sigkill_during_a_calibration_then_a_restart_takes_it_over(
    tmp_path: Path, db_url: str, board_images: list[tuple[str, bytes]]
) -> None:
    with serving(tmp_path / "first", env_for(db_url)) as first:
        with first.client() as http:
            cid = calibrate_every_model(http, CAM, board_images)
            # killed with detections stored for some images, and at least 4 images and
            # the whole fit still to go (some seconds of work)
            wait_detected(http, cid, 2)
        kill_server(first)

    with closing(Store(db_url)) as store:
        killed = snapshot(store)
        assert killed["profile_versions"] == []  # nothing half-written
        assert len(killed["detections"]) >= 2  # the work done before the kill is kept
        stored = store.load_inputs(cid)  # raises if a blob does not match its sha256
        assert [(i.name, i.data) for i in stored] == board_images  # inputs intact, in order
        assert store.get_job(cid).status == "running"  # until someone takes it over

    # The restarted server sees the dead server's process gone and takes the job over
    # at once, from the stored inputs and detections: no manual retry.
    with serving(tmp_path / "second", env_for(db_url)) as second, second.client() as http:
        wait_succeeded(http, cid, attempts=2, version=1)
        assert_one_version_by(http, CAM, cid)


def test_sigkilled_multi_worker_server_leaves_nothing_running(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    """``serve --workers 2``: a SIGKILL reaches only the supervisor; its HTTP workers (and
    their job workers) must not live on holding the port and the job."""
    env = env_for(f"sqlite:///{tmp_path / 'store.sqlite3'}")
    with serving(tmp_path / "first", env, workers=2) as first:
        with first.client() as http:
            cid = calibrate_every_model(http, CAM, board_images)
            wait_detected(http, cid, 1)
        kill_server(first)
        with pytest.raises(httpx.ConnectError):
            httpx.get(f"{first.url}/healthz", timeout=5)
    with closing(
        Store(env["UNDISTORT_DATABASE_URL"])
    ) as store:  # nothing of the killed server recorded anything after the kill
        job = store.get_job(cid)
        assert (job.status, job.attempts, job.profile_version) == ("running", 1, None)
    with serving(tmp_path / "second", env, workers=2) as second, second.client() as http:
        wait_succeeded(http, cid, attempts=2, version=1)


def test_simultaneous_calibrations_of_one_camera(
    tmp_path: Path, db_url: str, board_images: list[tuple[str, bytes]]
) -> None:
    """Two job workers finish the same work at about the same moment, twice over."""
    with serving(tmp_path, env_for(db_url, job_workers=2)) as server, server.client() as http:
        assert http.post("/cameras", json={"id": CAM}).status_code == 201
        cids = []
        for model in ("r2r4", "r2r4", "r1r2", "r1r2"):
            r = http.post(
                f"/cameras/{CAM}/calibrations",
                files=files(board_images[:4]),
                data={**FORM, "model": model},
            )
            assert r.status_code == 202, r.text
            cids.append(r.json()["calibration_id"])
        jobs = [wait_job(http.get, cid, timeout=300) for cid in cids]
        assert [j["status"] for j in jobs] == ["succeeded"] * 4, [j["error"] for j in jobs]
        assert sorted(j["profile_version"] for j in jobs) == [1, 2, 3, 4]
        versions = http.get(f"/cameras/{CAM}/profile/versions").json()
        assert [v["version"] for v in versions] == [1, 2, 3, 4]
        by_job = {j["id"]: j["profile_version"] for j in jobs}
        assert {v["calibration_id"]: v["version"] for v in versions} == by_job
        camera = http.get(f"/cameras/{CAM}").json()
        assert (camera["versions"], camera["active_version"]) == (4, 4)


# -- PostgreSQL restarted under load ------------------------------------------------------


@dataclass
class Outcome:
    at: float
    status: int | None  # None: no HTTP answer at all
    error: str | None = None


@dataclass
class Load:
    """Client threads sending reads and writes until stopped (at most ``limit`` requests each)."""

    url: str
    threads: int = 2
    limit: int = 20000
    outcomes: list[Outcome] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _workers: list[threading.Thread] = field(default_factory=list)

    def _run(self, k: int) -> None:
        requests: list[tuple[str, str, dict[str, Any]]] = [
            ("GET", f"/cameras/{CAM}/profile", {}),
            ("GET", f"/cameras/{CAM}/maps", {"params": {"map_type": "fixed16"}}),
            ("POST", f"/cameras/{CAM}/undistort-points", {"json": {"points": [[10.0, 20.0]]}}),
            ("POST", "/cameras", {"json": {"id": f"load-{k}-0"}}),
            ("GET", "/readyz", {}),
        ]
        with httpx.Client(base_url=self.url, timeout=30.0) as http:
            for i in range(self.limit):
                if self._stop.is_set():
                    return
                method, path, kw = requests[i % len(requests)]
                if path == "/cameras":
                    kw = {"json": {"id": f"load-{k}-{i}"}}
                try:
                    r = http.request(method, path, **kw)
                    body = r.json() if r.status_code >= 400 else None
                    self.outcomes.append(
                        Outcome(time.monotonic(), r.status_code, body and body.get("error"))
                    )
                except httpx.HTTPError as exc:
                    self.outcomes.append(Outcome(time.monotonic(), None, type(exc).__name__))
                time.sleep(0.01)  # pacing, not synchronisation: about 100 requests/s a thread

    def __enter__(self) -> Load:
        self._workers = [threading.Thread(target=self._run, args=(k,)) for k in range(self.threads)]
        for t in self._workers:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._workers:
            t.join(60)

    def since(self, t: float) -> list[Outcome]:
        return [o for o in list(self.outcomes) if o.at >= t]


@pytest.fixture
def pg_cluster() -> Iterator[PrivateCluster]:
    """A PostgreSQL cluster of this test's own (the shared server is never stopped)."""
    with private_cluster() as cluster:
        yield cluster


@pytest.mark.postgres
def test_postgres_restart_under_load_is_503_then_recovers(
    tmp_path: Path, pg_cluster: PrivateCluster, board_images: list[tuple[str, bytes]]
) -> None:
    server = start_server(tmp_path, env_for(pg_cluster.url))
    pid = server.proc.pid
    try:
        with server.client() as http:
            assert http.post("/cameras", json={"id": CAM}).status_code == 201
            profile = boards.true_profile().to_json()
            assert http.put(f"/cameras/{CAM}/profile", content=profile).status_code == 201
            # and a calibration in its worker process while the database goes away
            cid = calibrate_every_model(http, "calib-cam", board_images)
            wait_detected(http, cid, 1)
        with Load(server.url) as load:
            wait_for(lambda: any(o.status == 200 for o in load.outcomes), 30, "the load to run")
            stopped_at = time.monotonic()
            try:
                pg_cluster.stop()
                wait_for(
                    lambda: sum(o.status == 503 for o in load.since(stopped_at)) >= 10,
                    60,
                    "503s while PostgreSQL is down",
                )
            finally:
                pg_cluster.start()
                wait_for(pg_cluster.answers, 120, "PostgreSQL to answer again", 0.5)
            started_at = time.monotonic()
            wait_for(
                lambda: sum(o.status == 200 for o in load.since(started_at)) >= 20,
                60,
                "requests to succeed again",
            )
            recovered_at = time.monotonic()
            wait_for(lambda: len(load.since(recovered_at)) >= 20, 30, "more requests")
        down = load.since(stopped_at)
        # While it was down every answer was a clean 503 (or a success from a cache-free
        # path racing the stop); never a 500, never a dropped connection.
        assert {o.status for o in down} <= {200, 201, 503}, sorted(
            {(o.status, o.error) for o in down}, key=str
        )
        assert {o.error for o in down if o.status == 503} == {"unavailable"}
        after = load.since(recovered_at)
        assert all(o.status in (200, 201) for o in after), [(o.status, o.error) for o in after]
        assert server.proc.poll() is None and server.proc.pid == pid  # not restarted
        with server.client() as http:
            assert http.get("/readyz").status_code == 200
            assert http.get(f"/cameras/{CAM}/profile").text == profile
            # the calibration is not stuck: it finished, or failed and a retry finishes it
            if wait_job(http.get, cid, timeout=300)["status"] == "failed":
                retry_to_success(http, cid)
            assert_one_version_by(http, "calib-cam", cid)
    finally:
        server.stop()
