"""A SIGKILLed server takes its processes with it: under `serve --workers 2` the HTTP
workers, and the job worker computing a job below one of them (the job worker's parent
is SIGKILLed by the kernel here, as a one-process server would be).

The processes below are frozen with SIGSTOP before the kill, so no thread of theirs
can notice anything: only the kernel's parent-death signal (service.worker.die_with_parent)
ends them. Before it, a killed server's worker went on computing its job while
another server ran it again.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

from tests.support.jobs import calibrate_every_model, env_for, wait_detected
from tests.support.procs import alive, children, command_line
from tests.support.server import start_server, wait_for

#: Seconds the processes below a killed server get to be gone (the kernel acts at once).
GONE_WITHIN = 3.0


def _sqlite(tmp_path: Path) -> dict[str, str]:
    return env_for(f"sqlite:///{tmp_path / 'store.sqlite3'}")


def _kill_and_expect_gone(server_pid: int, frozen: list[int]) -> None:
    os.kill(server_pid, signal.SIGKILL)
    try:
        wait_for(lambda: not any(alive(p) for p in frozen), GONE_WITHIN, "the frozen processes")
    finally:
        for pid in frozen:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


def test_frozen_http_and_job_workers_die_with_their_sigkilled_supervisor(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    server = start_server(tmp_path, _sqlite(tmp_path), workers=2)
    try:
        with server.client() as http:
            cid = calibrate_every_model(http, "cam", board_images)
            wait_detected(http, cid, 1)  # the worker is past its start-up

        def spawned(pid: int) -> list[int]:
            """The processes multiprocessing started below ``pid`` (not its resource tracker)."""
            return [p for p in children(pid) if "spawn_main" in command_line(p) and alive(p)]

        http_workers = spawned(server.proc.pid)
        assert len(http_workers) == 2
        (job_worker,) = wait_for(
            lambda: [p for w in http_workers for p in spawned(w)], 60, "the job's worker"
        )
        below = [*http_workers, job_worker]
        for pid in below:
            os.kill(pid, signal.SIGSTOP)
        _kill_and_expect_gone(server.proc.pid, below)
        server.proc.wait(10)
    finally:
        server.stop()
