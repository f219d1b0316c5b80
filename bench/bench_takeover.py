"""Job takeover after SIGKILL of a replica (issue 12, jobs across replicas).

Two real ``undistort serve`` processes on one PostgreSQL schema of the shared
server (127.0.0.1:5432, made and dropped here), named as on two hosts
(``UNDISTORT_INSTANCE_NAME``) so that only the lease tells one that the other
died. A calibration of every model of the six rendered boards runs on one of
them; once it has detected an image, that server and its job worker are
SIGKILLed together (a lost host), and the other replica's view of the job is
polled. Reported per lease setting: the time from the SIGKILL to the start of
attempt 2 on the survivor (the job's ``started_at``), against the bound
lease + heartbeat + poll (the lease runs out at most a lease after the last
renewal; the survivor's reaper looks every heartbeat; its dispatcher claims
within a poll), and the time to the job's success.
"""

from __future__ import annotations

import datetime as dt
import os
import signal
import statistics
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

from sqlalchemy import create_engine, text

from tests.support import boards
from tests.support.jobs import calibrate_every_model, env_for, job_workers, wait_detected
from tests.support.server import Server, start_server, wait_for
from tests.support.service import PG_ADMIN_URL, wait_job

#: (lease, heartbeat, poll) seconds, and runs of each.
SETTINGS = [((2.0, 0.5, 0.2), 3), ((6.0, 1.0, 1.0), 2)]


def _kill_with_workers(server: Server) -> None:
    """SIGKILL the server and its job workers at once (the host is lost)."""
    workers = job_workers(server.proc.pid)
    os.kill(server.proc.pid, signal.SIGKILL)
    for pid in workers:
        os.kill(pid, signal.SIGKILL)
    server.proc.wait(10)


def _one_run(
    tmp: Path, url: str, lease: float, heartbeat: float, poll: float, images: Any
) -> tuple[float, float]:
    base = env_for(url, heartbeat_seconds=heartbeat, job_lease_seconds=lease, job_poll_seconds=poll)
    servers = [
        start_server(tmp / name, {**base, "UNDISTORT_INSTANCE_NAME": f"host-{name}"})
        for name in ("a", "b")
    ]
    try:
        with servers[0].client() as http:
            cid = calibrate_every_model(http, f"cam-{uuid.uuid4().hex[:8]}", images)
            wait_detected(http, cid, 1)
        owner = next(s for s in servers if job_workers(s.proc.pid))
        other = next(s for s in servers if s is not owner)
        with other.client() as http:
            killed = dt.datetime.now(dt.UTC)
            t0 = time.monotonic()
            _kill_with_workers(owner)
            job = wait_for(
                lambda: (
                    (j := http.get(f"/calibrations/{cid}").json())["attempts"] == 2
                    and j["started_at"]
                    and j
                ),
                120,
                "the takeover",
                0.05,
            )
            started = dt.datetime.fromisoformat(job["started_at"])
            done = wait_job(http.get, cid, timeout=600)
            assert done["status"] == "succeeded", done["error"]
            return (started - killed).total_seconds(), time.monotonic() - t0
    finally:
        for s in servers:
            s.stop()


def run() -> str:
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    images = boards.board_pngs()
    rows = []
    try:
        for (lease, heartbeat, poll), runs in SETTINGS:
            takeovers, totals = [], []
            for _ in range(runs):
                schema = f"bench_{uuid.uuid4().hex[:12]}"
                with admin.connect() as conn:
                    conn.execute(text(f'CREATE SCHEMA "{schema}"'))
                url = f"{PG_ADMIN_URL}?options=-csearch_path%3D{schema}"
                try:
                    with tempfile.TemporaryDirectory() as tmp:
                        took, total = _one_run(Path(tmp), url, lease, heartbeat, poll, images)
                    takeovers.append(took)
                    totals.append(total)
                finally:
                    with admin.connect() as conn:
                        conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
            rows.append(
                f"| {lease:g} s | {heartbeat:g} s | {poll:g} s | {runs} | "
                f"{statistics.median(takeovers):.2f} s ({min(takeovers):.2f}-{max(takeovers):.2f}) "
                f"| {lease + heartbeat + poll:.1f} s | {statistics.median(totals):.1f} s |"
            )
    finally:
        admin.dispose()
    return "\n".join(
        [
            "## Job takeover after SIGKILL of a replica",
            "",
            "Two `undistort serve` replicas (one job worker each) on one PostgreSQL schema, named",
            "as on two hosts; the one running a calibration of every model on the six rendered",
            "boards is SIGKILLed with its worker once an image is detected. Takeover: SIGKILL to",
            "the start of attempt 2 on the other replica (the job's `started_at`; median, range).",
            "Bound: lease + heartbeat + poll. Done: SIGKILL to the job's success (detections of",
            "the first attempt are reused; the survivor starts its first worker process, whose",
            "imports take seconds on a loaded machine). A server restarted on the same host (same",
            "`UNDISTORT_INSTANCE_NAME`) takes over at once instead (its predecessor's pid is gone).",
            "",
            "| lease | heartbeat | poll | runs | takeover | bound | done |",
            "| --- | --- | --- | --- | --- | --- | --- |",
            *rows,
        ]
    )
