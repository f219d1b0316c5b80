"""`undistort serve` that cannot open its database: one line on stderr naming the data
directory or the database host and what is wrong, exit status 1, no traceback.

Real processes. A read-only data directory is one the server's user cannot write: the
server runs as ``nobody`` when the tests run as root (root writes anywhere).
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

from tests.support.server import UNDISTORT, free_port

NOBODY = 65534


def serve(env: dict[str, str], as_nobody: bool = False) -> subprocess.CompletedProcess[str]:
    command = [UNDISTORT, "serve", "--host", "127.0.0.1", "--port", str(free_port())]
    if as_nobody and os.geteuid() == 0:
        command = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", *command]
    return subprocess.run(
        command, env={**os.environ, **env}, capture_output=True, text=True, timeout=60
    )


def one_line(done: subprocess.CompletedProcess[str]) -> str:
    assert done.returncode == 1, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith("undistort serve: cannot use the "), lines[0]
    return lines[0]


def test_a_database_that_refuses_connections_is_named_with_its_host(tmp_path: Path) -> None:
    port = free_port()  # nothing listens there
    url = f"postgresql+psycopg://u:secret@127.0.0.1:{port}/undistort"
    line = one_line(serve({"UNDISTORT_DATABASE_URL": url}))
    assert f"the database undistort at 127.0.0.1:{port} (UNDISTORT_DATABASE_URL)" in line
    assert "Connection refused" in line and "secret" not in line


def test_a_read_only_data_directory_is_named_and_nothing_is_written() -> None:
    # not under tmp_path: pytest's directories are closed to other users
    with tempfile.TemporaryDirectory() as tmp:
        top = Path(tmp)
        top.chmod(0o755)
        data = top / "data"
        data.mkdir(mode=0o555)
        cache = top / "numba"  # numba's cache beside the sources is not nobody's either
        cache.mkdir(mode=0o777)
        cache.chmod(0o777)
        env = {"UNDISTORT_DATA_DIR": str(data), "NUMBA_CACHE_DIR": str(cache)}
        line = one_line(serve(env, as_nobody=True))
        assert f"the data directory {data} (UNDISTORT_DATA_DIR" in line
        assert f"{data} is not writable by this user" in line
        assert list(data.iterdir()) == []
