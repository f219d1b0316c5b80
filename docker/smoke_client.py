"""The HTTP half of docker/smoke-test.sh: talks to the container on 127.0.0.1.

Run with the project's venv (it uses calib on the host as the reference):

    smoke_client.py calibrate URL --token T --camera ID     # camera, images, job, maps
    smoke_client.py start-job URL --token T --camera ID [--freeze PID...]  # print its id
    smoke_client.py thaw PID                                # SIGCONT once SIGTERM is pending
    smoke_client.py resumed URL --token T --job CID          # the requeued job ran to the end
    smoke_client.py slow-request URL --token T --flag-dir DIR  # in flight across SIGTERM
    smoke_client.py replicas URL --other URL2 --token T --camera ID --profile FILE
    smoke_client.py pg-create|pg-drop ADMIN_URL DATABASE

Every check that fails raises SystemExit with a message saying what was expected.
"""

from __future__ import annotations

import argparse
import io
import os
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import httpx
import numpy as np

from calib.maps import build_maps
from calib.models import make_model
from calib.profiles import Profile
from calib.simulate import VirtualCamera, chessboard_camera, render_chessboards

PATTERN = "9x6"
SQUARE_SIZE = 25.0
IMAGE_SIZE = (640, 480)
FOCAL = 560.0
TRUTH = make_model("r2r4", {"k1": -0.18, "k2": 0.05})  # barrel, a few px at the corners
JOB_TIMEOUT = 150.0  # s; a job takes seconds, plus numba compiling in a fresh container
#: Largest difference between the served maps and the host's build_maps, in pixels.
#: Same code and the same pinned numpy/numba on the same CPU: expected 0.
MAP_TOLERANCE = 1e-4
THAW_TIMEOUT = 20.0  # s from SIGTERM to the server signalling its frozen worker


def fail(message: str) -> None:
    raise SystemExit(f"smoke_client: FAILED: {message}")


def expect(response: httpx.Response, status: int, what: str) -> httpx.Response:
    if response.status_code != status:
        fail(f"{what}: expected HTTP {status}, got {response.status_code}: {response.text[:500]}")
    return response


def synthetic_pngs(count: int) -> list[tuple[str, bytes]]:
    """Chessboard photographs rendered by the project's simulator, as PNG files."""
    camera = simulated_camera(count)
    cols, rows = (int(n) for n in PATTERN.split("x"))
    images = render_chessboards(
        camera,
        (cols, rows),
        SQUARE_SIZE,
        blur_sigma=0.6,
        noise_sigma=1.0,
        rng=np.random.default_rng(6),
    )
    out = []
    for k, image in enumerate(images):
        ok, buf = cv2.imencode(".png", image)
        if not ok:
            fail("cv2.imencode could not write a PNG of a simulated view")
        out.append((f"view{k:02d}.png", buf.tobytes()))
    return out


def simulated_camera(count: int) -> VirtualCamera:
    cols, rows = (int(n) for n in PATTERN.split("x"))
    return chessboard_camera(TRUTH, (cols, rows), SQUARE_SIZE, IMAGE_SIZE, FOCAL, views=count)


def post_calibration(client: httpx.Client, camera: str, count: int) -> str:
    files = [("images", (name, data, "image/png")) for name, data in synthetic_pngs(count)]
    data = {"pattern": PATTERN, "square_size": str(SQUARE_SIZE), "model": "piecewise"}
    r = expect(
        client.post(f"/cameras/{camera}/calibrations", files=files, data=data),
        202,
        "POST calibrations",
    )
    body = r.json()
    if body.get("status") != "queued" or not body.get("calibration_id"):
        fail(f"POST calibrations: unexpected body {body}")
    return str(body["calibration_id"])


def wait_job(client: httpx.Client, cid: str) -> dict:
    deadline = time.monotonic() + JOB_TIMEOUT
    last = None
    while time.monotonic() < deadline:
        job = expect(client.get(f"/calibrations/{cid}"), 200, "GET calibration").json()
        state = (job["status"], job["progress"]["fraction"])
        if state != last:
            print(f"  job {cid[:8]}: {job['status']} {job['progress']}", file=sys.stderr)
            last = state
        if job["status"] == "succeeded":
            return job
        if job["status"] == "failed":
            fail(f"calibration {cid} failed: {job.get('error')}")
        time.sleep(0.5)
    fail(f"calibration {cid} did not finish within {JOB_TIMEOUT:.0f} s (last: {last})")
    raise AssertionError  # unreachable


def check_maps(client: httpx.Client, camera: str, version: int) -> None:
    """Served maps equal the host's build_maps for the served profile."""
    r = expect(
        client.get(f"/cameras/{camera}/profile", params={"version": version}), 200, "profile"
    )
    profile = Profile.from_json(r.content)
    for map_type, alpha in (("float32", None), ("fixed16", 0.0)):
        params: dict[str, str | float] = {"map_type": map_type}
        if alpha is not None:
            params["alpha"] = alpha
        r = expect(client.get(f"/cameras/{camera}/maps", params=params), 200, f"maps {params}")
        if r.headers.get("x-profile-version") != str(version):
            fail(f"maps: X-Profile-Version {r.headers.get('x-profile-version')}, want {version}")
        etag = r.headers.get("etag")
        served = np.load(io.BytesIO(r.content))
        ref = build_maps(
            profile.intrinsics, profile.model, profile.image_size, alpha=alpha, map_type=map_type
        )
        w, h = profile.image_size
        if served["map1"].shape[:2] != (h, w):
            fail(f"maps {map_type}: shape {served['map1'].shape}, want ({h}, {w}, ...)")
        if map_type == "float32":
            diff = max(
                float(np.max(np.abs(served["map1"] - ref.map1))),
                float(np.max(np.abs(served["map2"] - ref.map2))),
            )
            if not diff <= MAP_TOLERANCE:
                fail(f"maps float32 differ from build_maps by {diff} px")
        else:
            if not (
                np.array_equal(served["map1"], ref.map1)
                and np.array_equal(served["map2"], ref.map2)
            ):
                n = int(np.count_nonzero(served["map1"] != ref.map1))
                fail(f"maps fixed16 differ from build_maps ({n} map1 entries)")
        if not np.allclose(served["camera_matrix"], ref.camera_matrix, rtol=0, atol=1e-9):
            fail(f"maps {map_type}: camera_matrix {served['camera_matrix']} != {ref.camera_matrix}")
        if tuple(int(v) for v in served["roi"]) != tuple(ref.roi):
            fail(f"maps {map_type}: roi {served['roi']} != {ref.roi}")
        r = client.get(f"/cameras/{camera}/maps", params=params, headers={"If-None-Match": etag})
        expect(r, 304, f"maps {map_type} with If-None-Match")
        print(f"  maps {map_type} {w}x{h} equal to build_maps, ETag {etag} -> 304", file=sys.stderr)


def check_fit(client: httpx.Client, camera: str, version: int) -> None:
    """The profile the container fitted is the simulated camera (a loose check)."""
    r = expect(
        client.get(f"/cameras/{camera}/profile", params={"version": version}), 200, "profile"
    )
    profile = Profile.from_json(r.content)
    if profile.image_size != IMAGE_SIZE:
        fail(f"profile image_size {profile.image_size}, simulated {IMAGE_SIZE}")
    K = profile.intrinsics
    # 1 % of the focal length: far looser than the fit (noise 1 grey level), far tighter
    # than a calibration that went wrong.
    if abs(K.alpha - FOCAL) > 0.01 * FOCAL or abs(K.beta - FOCAL) > 0.01 * FOCAL:
        fail(f"fitted focal lengths ({K.alpha:.2f}, {K.beta:.2f}) px, simulated {FOCAL}")
    print(
        f"  fitted {profile.model.id}: focal ({K.alpha:.2f}, {K.beta:.2f}) px, simulated {FOCAL}",
        file=sys.stderr,
    )


def cmd_calibrate(client: httpx.Client, args: argparse.Namespace) -> None:
    expect(client.get("/healthz"), 200, "healthz")
    expect(client.get("/readyz"), 200, "readyz")
    camera = args.camera
    anonymous = httpx.Client(base_url=str(client.base_url), timeout=client.timeout)
    expect(anonymous.post("/cameras", json={"id": camera}), 401, "POST /cameras without a token")
    wrong = {"Authorization": "Bearer not-the-token"}
    expect(anonymous.post("/cameras", json={"id": camera}, headers=wrong), 403, "wrong token")
    expect(
        client.post("/cameras", json={"id": camera, "description": "container smoke test"}),
        201,
        "POST /cameras",
    )
    cid = post_calibration(client, camera, args.views)
    job = wait_job(client, cid)
    version = job["profile_version"]
    if not isinstance(version, int):
        fail(f"succeeded job has no profile_version: {job}")
    print(f"  calibration {cid[:8]} -> profile version {version}", file=sys.stderr)
    check_fit(client, camera, version)
    check_maps(client, camera, version)
    if args.save_profile:
        r = client.get(f"/cameras/{camera}/profile", params={"version": version})
        with open(args.save_profile, "wb") as f:
            f.write(expect(r, 200, "profile").content)
    metrics = expect(client.get("/metrics"), 200, "metrics").text
    if "# TYPE" not in metrics:
        fail(f"/metrics is not Prometheus text: {metrics[:200]}")


def cmd_start_job(client: httpx.Client, args: argparse.Namespace) -> None:
    """Queue a job; with --freeze, SIGSTOP the worker as soon as it runs the job.

    A calibration of simulated views takes a second or two, too short to be sure
    of sending SIGTERM while it runs; the frozen worker keeps it running as long as
    needed (the shell thaws it once the server has told it to stop, see ``thaw``).
    """
    cid = post_calibration(client, args.camera, args.views)
    if args.freeze:
        deadline = time.monotonic() + JOB_TIMEOUT
        while True:
            job = expect(client.get(f"/calibrations/{cid}"), 200, "GET calibration").json()
            if job["status"] == "running":
                for pid in args.freeze:
                    os.kill(pid, signal.SIGSTOP)
                break
            if job["status"] != "queued":
                fail(f"job {cid} was {job['status']} before it could be frozen while running")
            if time.monotonic() > deadline:
                fail(f"job {cid} did not start running within {JOB_TIMEOUT:.0f} s")
            time.sleep(0.01)
        print(
            f"  job {cid[:8]} running, worker {args.freeze} frozen: {job['progress']}",
            file=sys.stderr,
        )
    print(cid)


def thaw(pid: int, timeout: float) -> None:
    """SIGCONT a frozen worker once a SIGTERM is pending for it (the server stopping it).

    Thawed earlier, it could finish the job before the server stops it. Thawed after
    ``timeout`` in any case, so that a server that never signals its workers is seen
    (the job then is not interrupted, and the next check says so).
    """
    deadline = time.monotonic() + timeout
    sigterm = 1 << (signal.SIGTERM - 1)
    while time.monotonic() < deadline:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except FileNotFoundError:
            return
        pending = 0
        for line in status.splitlines():
            if line.startswith(("SigPnd:", "ShdPnd:")):
                pending |= int(line.split()[1], 16)
        if pending & sigterm:
            break
        time.sleep(0.02)
    else:
        print(f"  worker {pid} got no SIGTERM within {timeout:.0f} s; thawing it", file=sys.stderr)
    os.kill(pid, signal.SIGCONT)


def cmd_slow_request(client: httpx.Client, args: argparse.Namespace) -> None:
    """A request in flight across SIGTERM: it must still be answered.

    The body (a camera to create) is streamed in two parts. After the first is on
    the wire (and a second for the server to read the head), ``DIR/started``
    appears; the shell then sends SIGTERM and creates ``DIR/go``, and the rest is
    sent. uvicorn lets requests in progress finish before it stops.
    """
    flags = Path(args.flag_dir)

    def body() -> Iterator[bytes]:
        yield b'{"id": "in-flight-cam", '
        time.sleep(1.0)  # the server reads the request head; nothing to poll for it
        (flags / "started").touch()
        deadline = time.monotonic() + 60
        while not (flags / "go").exists():
            if time.monotonic() > deadline:
                fail("slow request: no go from the shell within 60 s")
            time.sleep(0.05)
        yield b'"description": "sent across SIGTERM"}'

    r = client.post("/cameras", content=body(), headers={"Content-Type": "application/json"})
    expect(r, 201, "a request in flight when SIGTERM came")
    print("  the request in flight across SIGTERM was answered: 201", file=sys.stderr)


def cmd_resumed(client: httpx.Client, args: argparse.Namespace) -> None:
    """The job cut off by SIGTERM went back to the queue; the new container runs it.

    Two starts: the one SIGTERM cut off and the one that finished (a job that had
    finished before SIGTERM would show one, a job marked failed would not finish).
    """
    job = wait_job(client, args.job)
    print(
        f"  job {args.job[:8]} after restart: {job['status']}, attempts {job['attempts']}, "
        f"profile version {job['profile_version']}",
        file=sys.stderr,
    )
    if job["attempts"] != 2:
        fail(
            "the job cut off by SIGTERM should have run twice (cut off, then to the end), "
            f"it ran {job['attempts']} time(s)"
        )
    check_maps(client, job["camera_id"], job["profile_version"])


def cmd_replicas(client: httpx.Client, args: argparse.Namespace) -> None:
    """Two servers on one PostgreSQL database: a profile put to one is served by the other."""
    other = httpx.Client(base_url=args.other, headers=dict(client.headers), timeout=client.timeout)
    for c in (client, other):
        expect(c.get("/readyz"), 200, f"readyz of {c.base_url}")
    camera = args.camera
    expect(client.post("/cameras", json={"id": camera}), 201, "POST /cameras on replica 1")
    with open(args.profile, "rb") as f:
        document = f.read()
    r = client.put(
        f"/cameras/{camera}/profile", content=document, headers={"Content-Type": "application/json"}
    )
    if r.status_code not in (200, 201):
        fail(f"PUT profile on replica 1: HTTP {r.status_code}: {r.text[:300]}")
    expect(other.get(f"/cameras/{camera}"), 200, "the camera created on replica 1, on replica 2")
    params = {"map_type": "fixed16", "alpha": 0.0}
    one = expect(client.get(f"/cameras/{camera}/maps", params=params), 200, "maps on replica 1")
    two = expect(other.get(f"/cameras/{camera}/maps", params=params), 200, "maps on replica 2")
    if one.headers["etag"] != two.headers["etag"] or one.content != two.content:
        fail(f"replicas disagree: ETag {one.headers['etag']} vs {two.headers['etag']}")
    r = other.get(
        f"/cameras/{camera}/maps", params=params, headers={"If-None-Match": one.headers["etag"]}
    )
    expect(r, 304, "replica 2 with replica 1's ETag")
    check_maps(other, camera, int(two.headers["x-profile-version"]))
    print(f"  both replicas serve {camera} with ETag {one.headers['etag']}", file=sys.stderr)


def cmd_pg(admin_url: str, action: str, database: str) -> None:
    """Create or drop the smoke test's own database on the PostgreSQL server."""
    import psycopg

    if not database.startswith("undistort_smoke_"):
        fail(f"refusing to touch database {database!r}")
    deadline = time.monotonic() + 30  # a server restarting (tests do that) comes back
    while True:
        try:
            conn = psycopg.connect(admin_url, autocommit=True, connect_timeout=5)
            break
        except psycopg.OperationalError as exc:
            if time.monotonic() > deadline:
                fail(f"PostgreSQL at {urlsplit(admin_url).netloc} does not answer: {exc}")
            time.sleep(1)
    with conn:
        if action == "create":
            conn.execute(f'CREATE DATABASE "{database}"')
        else:
            conn.execute(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)')


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "thaw":
        thaw(int(sys.argv[2]), THAW_TIMEOUT)
        return
    if len(sys.argv) == 4 and sys.argv[1] in ("pg-create", "pg-drop"):
        if urlsplit(sys.argv[2]).hostname != "127.0.0.1":
            fail(f"the smoke test only talks to 127.0.0.1, not {sys.argv[2]}")
        cmd_pg(sys.argv[2], sys.argv[1].removeprefix("pg-"), sys.argv[3])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, func in (
        ("calibrate", cmd_calibrate),
        ("start-job", cmd_start_job),
        ("resumed", cmd_resumed),
        ("slow-request", cmd_slow_request),
        ("replicas", cmd_replicas),
    ):
        p = sub.add_parser(name)
        p.add_argument("url")
        p.add_argument("--token", required=True)
        p.add_argument("--camera", default="smoke-cam")
        p.add_argument("--views", type=int, default=8)
        p.add_argument("--job")
        p.add_argument("--save-profile", help="calibrate: write the profile JSON here")
        p.add_argument("--profile", help="replicas: the profile JSON to import")
        p.add_argument("--other", help="replicas: the second server's URL")
        p.add_argument("--flag-dir", help="slow-request: where the started/go files are")
        p.add_argument(
            "--freeze", type=int, nargs="*", help="start-job: host pids of the job workers"
        )
        p.set_defaults(func=func)
    args = parser.parse_args()
    for url in (args.url, args.other or args.url):
        if urlsplit(url).hostname != "127.0.0.1":
            fail(f"the smoke test only talks to 127.0.0.1, not {url}")
    headers = {"Authorization": f"Bearer {args.token}"}
    with httpx.Client(base_url=args.url, headers=headers, timeout=60.0) as client:
        args.func(client, args)


if __name__ == "__main__":
    main()
