"""Security checks: tokens never logged, constant-time token comparison, upload limits
enforced while the body streams in, no CORS unless configured, and camera ids and
file names never used as paths.

Most run against one real ``undistort serve`` with write and read tokens set and a
256 KiB upload limit (tests/service/test_api.py has the in-process versions of the
auth, limit and CORS rules; these check the real process and its log).
"""

from __future__ import annotations

import ast
import logging
import select
import socket
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
from fastapi.testclient import TestClient

import service
from service import auth as auth_module
from service.main import create_app
from tests.support import boards
from tests.support.hardening import answer_of, request_head, status_of
from tests.support.server import Server, serving
from tests.support.service import ROOT, make_settings, wait_job

TOKEN = f"write-{uuid.uuid4().hex}"
READ_TOKEN = f"read-{uuid.uuid4().hex}"
NEAR_MISS = TOKEN[:-4] + "beef"  # a wrong token that must not be logged either
SECRETS = (TOKEN, READ_TOKEN, NEAR_MISS)
LIMIT = 256 * 1024
CAM = "sec-cam"


def auth(token: str = TOKEN) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    env = {
        "UNDISTORT_API_TOKENS": f"{TOKEN},another-token",
        "UNDISTORT_READ_TOKENS": READ_TOKEN,
        "UNDISTORT_MAX_UPLOAD_BYTES": str(LIMIT),
        "UNDISTORT_MAX_DOCUMENT_BYTES": str(LIMIT),
        "UNDISTORT_JOB_WORKERS": "1",
    }
    with serving(tmp_path_factory.mktemp("secured"), env) as server:
        with server.client(headers=auth()) as http:
            assert http.post("/cameras", json={"id": CAM}).status_code == 201
            profile = boards.true_profile().to_json()
            assert http.put(f"/cameras/{CAM}/profile", content=profile).status_code == 201
        yield server


def exercise(http: Any) -> list[str]:
    """Requests with right, wrong and missing tokens, succeeding and failing; their bodies."""
    calls: list[tuple[str, str, dict[str, Any]]] = [
        ("POST", "/cameras", {"json": {"id": "tok-cam"}, "headers": auth()}),
        ("POST", "/cameras", {"json": {"id": "tok-cam2"}, "headers": auth(NEAR_MISS)}),
        ("POST", "/cameras", {"json": {"id": "tok-cam3"}, "headers": auth(READ_TOKEN)}),
        ("POST", "/cameras", {"json": {"id": "tok-cam4"}}),
        ("POST", "/cameras", {"json": {"id": "bad/id"}, "headers": auth()}),
        ("POST", "/cameras", {"json": {"id": "x"}, "headers": {"Authorization": f"Basic {TOKEN}"}}),
        ("GET", "/cameras", {"headers": auth(READ_TOKEN)}),
        ("GET", "/cameras", {"headers": auth(NEAR_MISS)}),
        ("GET", "/cameras/nope/maps", {"headers": auth(READ_TOKEN)}),
        ("PUT", "/cameras/tok-cam/profile", {"content": b"{broken", "headers": auth()}),
        ("GET", "/metrics", {}),
    ]
    bodies = []
    for method, path, kw in calls:
        r = http.request(method, path, **kw)
        assert r.status_code < 500, (method, path, r.status_code, r.text)
        bodies.append(r.text)
    return bodies


def assert_no_secret(text: str, where: str) -> None:
    for secret in SECRETS:
        assert secret not in text, f"a token appears in {where}"


# -- tokens -------------------------------------------------------------------------------


def test_tokens_never_logged_in_process(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Every logger at DEBUG (the service's, SQLAlchemy's statements and parameters, ...)."""
    caplog.set_level(logging.DEBUG)
    caplog.set_level(logging.DEBUG, logger="sqlalchemy")  # its own default is WARNING
    settings = make_settings(tmp_path, api_tokens=f"{TOKEN},other", read_tokens=READ_TOKEN)
    with TestClient(create_app(settings)) as client:
        bodies = exercise(client)
    names = {r.name for r in caplog.records}
    assert {"service.main", "sqlalchemy.engine.Engine"} <= names, names  # it saw the work
    logged = "\n".join(
        f"{r.name} {r.getMessage()} {r.exc_text or ''} {r.stack_info or ''}" for r in caplog.records
    )
    assert_no_secret(logged, "the log")
    assert_no_secret("\n".join(bodies), "a response")


def test_tokens_never_logged_by_the_server(secured: Server) -> None:
    with secured.client() as http:
        bodies = exercise(http)
        metrics = http.get("/metrics").text
    assert_no_secret("\n".join(bodies), "a response")
    assert_no_secret(metrics, "/metrics")
    assert_no_secret(secured.log.read_text(errors="replace"), "the server log")


def test_token_comparison_is_constant_time(monkeypatch: pytest.MonkeyPatch) -> None:
    source = Path(auth_module.__file__).read_text()
    tree = ast.parse(source)
    func = next(
        n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == "token_matches"
    )
    called = {ast.unparse(n.func) for n in ast.walk(func) if isinstance(n, ast.Call)}
    assert called & {"hmac.compare_digest", "secrets.compare_digest"}, called
    # no ==, !=, in or startswith on a token anywhere in the auth code
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare) and any(
            isinstance(op, ast.Eq | ast.NotEq | ast.In | ast.NotIn) for op in node.ops
        ):
            names = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
            text = ast.unparse(node)
            assert not names & {"token", "tokens", "given", "given_b", "credentials"}, text
            assert "credentials" not in text, text
    # every configured token is compared, whichever matches: no early exit
    seen: list[bytes] = []
    real = auth_module.hmac.compare_digest

    def counting(a: bytes, b: bytes) -> bool:
        seen.append(b)
        return real(a, b)

    monkeypatch.setattr(auth_module.hmac, "compare_digest", counting)
    tokens = ("first", "second", "third")
    for given in ("first", "third", "nope"):
        seen.clear()
        assert auth_module.token_matches(given, tokens) == (given in tokens)
        assert seen == [t.encode() for t in tokens]


# -- upload limits while streaming ------------------------------------------------------------


def _connect(server: Server) -> socket.socket:
    parts = urlsplit(server.url)
    assert parts.hostname == "127.0.0.1"
    return socket.create_connection((parts.hostname, parts.port or 80), timeout=30)


def _read_response(sock: socket.socket) -> tuple[int, bytes]:
    """The status and the first bytes of the answer (whatever arrived before the close,
    or within 30 s)."""
    deadline = time.monotonic() + 30

    def enough(data: bytes) -> bool:
        return len(data.partition(b"\r\n\r\n")[2]) >= 20 or time.monotonic() > deadline

    data = answer_of(sock, whole=enough)
    return status_of(data), data


UPLOADS = [
    ("PUT", f"/cameras/{CAM}/profile", "application/json"),
    ("POST", f"/cameras/{CAM}/undistort", "image/png"),
    ("POST", f"/cameras/{CAM}/calibrations", "multipart/form-data; boundary=BOUNDARY"),
]


@pytest.mark.parametrize(("method", "path", "content_type"), UPLOADS)
def test_declared_huge_body_is_refused_before_it_is_sent(
    secured: Server, method: str, path: str, content_type: str
) -> None:
    with _connect(secured) as sock:
        headers = {**auth(), "Content-Type": content_type, "Content-Length": str(10**9)}
        sock.sendall(request_head(method, path, headers))  # and not one byte of the body
        status, data = _read_response(sock)
    assert status == 413, data[:300]
    assert b'"too_large"' in data and str(LIMIT).encode() in data


@pytest.mark.parametrize(("method", "path", "content_type"), UPLOADS)
def test_slow_chunked_body_is_refused_once_over_the_limit(
    secured: Server, method: str, path: str, content_type: str
) -> None:
    """No Content-Length: the server counts while the body streams in and answers 413
    long before the client has sent its 64 MiB."""
    total, chunk = 64 * 2**20, 16 * 1024
    sent = 0
    with _connect(secured) as sock:
        headers = {**auth(), "Content-Type": content_type, "Transfer-Encoding": "chunked"}
        sock.sendall(request_head(method, path, headers))
        prefix = (
            b'--BOUNDARY\r\nContent-Disposition: form-data; name="images"; filename="a.png"\r\n\r\n'
        )
        if "multipart" in content_type:
            sock.sendall(f"{len(prefix):x}\r\n".encode() + prefix + b"\r\n")
        while sent < total:
            answered, _, _ = select.select([sock], [], [], 0)
            if answered:
                break
            try:
                sock.sendall(f"{chunk:x}\r\n".encode() + b"\0" * chunk + b"\r\n")
            except (BrokenPipeError, ConnectionResetError):
                break
            sent += chunk
            time.sleep(0.001)  # a slow client (pacing, not synchronisation)
        status, data = _read_response(sock)
    assert status == 413, (sent, data[:300])
    assert b'"too_large"' in data
    # the answer came once the limit was passed, not after the whole body: allow for
    # what the loopback socket buffers held
    assert sent < LIMIT + 2 * 2**20, sent  # measured: the limit plus one or two chunks


# -- CORS ---------------------------------------------------------------------------------


def test_no_cors_headers_unless_configured(secured: Server) -> None:
    origin = {"Origin": "http://evil.example"}
    with secured.client() as http:
        answers = [
            http.get("/cameras", headers={**origin, **auth(READ_TOKEN)}),
            http.get(f"/cameras/{CAM}/maps", headers={**origin, **auth(READ_TOKEN)}),
            http.options(
                "/cameras",
                headers={**origin, "Access-Control-Request-Method": "POST"},
            ),
            http.post("/cameras", json={"id": "cors-cam"}, headers={**origin, **auth()}),
        ]
    for r in answers:
        assert not [h for h in r.headers if h.lower().startswith("access-control-")], (
            r.request.method,
            r.request.url,
            dict(r.headers),
        )
    assert answers[0].status_code == 200 and answers[3].status_code == 201


# -- ids and names are not paths ------------------------------------------------------------------


def test_uploaded_file_names_are_never_paths(
    secured: Server, board_images: list[tuple[str, bytes]]
) -> None:
    marker = f"undistort-pwn-{uuid.uuid4().hex[:12]}"
    names = [
        f"../../../../../../../../tmp/{marker}-a.png",
        f"/tmp/{marker}-b.png",
        f"..\\..\\..\\{marker}-c.png",
        f"data/../../{marker}-d.png",
        f"%2e%2e%2f{marker}-e.png",
        f"~/{marker}-f.png",
    ]
    data_dir = secured.log.parent / "data"
    files = [
        ("images", (n, data, "image/png")) for n, (_, data) in zip(names, board_images, strict=True)
    ]
    with secured.client(headers=auth()) as http:
        r = http.post(
            f"/cameras/{CAM}/calibrations",
            files=files,
            data={"pattern": "9x6", "square_size": "1", "model": "r2r4"},
        )
        assert r.status_code == 202, r.text
        job = wait_job(http.get, r.json()["calibration_id"])
        points = http.post(
            f"/cameras/{CAM}/calibrations",
            files={"points": (f"../../{marker}-g.json", b"{}", "application/json")},
        )
    assert job["status"] == "succeeded", job["error"]
    assert [d["name"] for d in job["detections"]] == names  # kept verbatim, as names
    assert points.status_code == 422 and f"{marker}-g.json" in points.json()["detail"]
    # nothing was written where a name points, from the server's working directory
    # (the repository), its data directory or its home, nor anywhere under /tmp's top
    for base in (ROOT, data_dir, Path.home(), Path("/")):
        for name in names:
            for variant in (name, name.replace("\\", "/")):
                target = base / variant.replace("~/", str(Path.home()) + "/")
                assert not target.exists(), target
    assert not list(Path("/tmp").glob(f"*{marker}*"))
    database = {"undistort.sqlite3", "undistort.sqlite3-wal", "undistort.sqlite3-shm"}
    assert {p.name for p in data_dir.rglob("*")} <= database  # only the database files


#: The filesystem calls of the server side (every module but the CLI and the line's
#: client), as "module:function: call"; each is fed by settings, never by a request.
SERVER_FILE_CALLS = {
    "service/db.py:make_engine: Path(parsed.database).parent.mkdir",
    "service/db.py:make_engine: Path",
    # a job worker reads its server's parent pid from /proc/<pid>/stat (a fixed
    # path of a pid, never a name from a request)
    "service/worker.py:_parent_of: open",
    # a start-up failure names the SQLite file's directory and what is wrong with it
    "service/startup.py:_where: Path",
    "service/startup.py:_dir_problem: Path",
    "service/startup.py:_dir_problem: os.access",
}
#: Methods that touch the filesystem (str.join or list.remove are not among them).
_FS_METHODS = {
    "read_bytes", "read_text", "write_bytes", "write_text", "mkdir", "unlink", "rename",
    "rmdir", "touch", "iterdir", "glob", "rglob", "symlink_to", "chmod", "makedirs", "listdir",
}  # fmt: skip
#: Module functions that are not about files.
_NOT_FS = {
    "os.getpid", "os.getppid", "os.getuid", "os.kill", "os._exit", "os.cpu_count", "os.getenv", "os.environ.get",
}  # fmt: skip


def _is_fs_call(call: ast.Call, pathlib_names: set[str]) -> bool:
    f = call.func
    if isinstance(f, ast.Name):
        return f.id == "open" or f.id in pathlib_names
    if not isinstance(f, ast.Attribute):
        return False
    text = ast.unparse(f)
    if text.startswith(("os.", "shutil.", "tempfile.")):
        return text not in _NOT_FS
    return f.attr in _FS_METHODS


def test_server_code_touches_files_only_where_settings_say() -> None:
    package = Path(service.__file__).parent
    found = set()
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package.parent).as_posix()
        if rel.startswith(("service/cli/", "service/migrations/")) or rel == "service/client.py":
            continue
        tree = ast.parse(path.read_text())
        pathlib_names = {
            a.asname or a.name
            for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom) and n.module == "pathlib"
            for a in n.names
        }
        for func in ast.walk(tree):
            if not isinstance(func, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for call in ast.walk(func):
                if isinstance(call, ast.Call) and _is_fs_call(call, pathlib_names):
                    found.add(f"{rel}:{func.name}: {ast.unparse(call.func)}")
    assert found == SERVER_FILE_CALLS
