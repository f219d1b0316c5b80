"""The real server (``undistort serve`` on a loopback port) over HTTP, and the Python client."""

from __future__ import annotations

import hashlib
import io
import itertools
import os
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from calib.checks.verify import verify_detections
from calib.maps import build_maps
from calib.profiles import Profile
from calib.targets import ChessboardTarget, decode_image, detect_images
from service.client import (
    CalibrationFailedError,
    UndistortClient,
    UndistortError,
    VerificationFailedError,
)
from tests.support import boards
from tests.support.server import Server, serving, start_server, wait_for
from tests.support.service import wait_job

FORM = {"pattern": "9x6", "square_size": "1.0", "model": "r2r4"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(tmp_path_factory.mktemp("server"), {"UNDISTORT_JOB_WORKERS": "1"}) as s:
        yield s


@pytest.fixture(scope="module")
def calibrated(server: Server, board_images: list[tuple[str, bytes]]) -> dict[str, Any]:
    """A camera calibrated over HTTP from the rendered boards; the finished job."""
    with server.client() as http:
        assert http.post("/cameras", json={"id": "line3-cam1"}).status_code == 201
        files = [("images", (n, b, "image/png")) for n, b in board_images]
        r = http.post("/cameras/line3-cam1/calibrations", files=files, data=FORM)
        assert r.status_code == 202, r.text
        job = wait_job(http.get, r.json()["calibration_id"])
        assert job["status"] == "succeeded", job["error"]
        return job


def npz(content: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(content)) as z:
        return {k: z[k] for k in z.files}


def test_flow_over_http(server: Server, calibrated: dict[str, Any]) -> None:
    with server.client() as http:
        # the job said which version it made; that is the active profile
        r = http.get("/cameras/line3-cam1/profile")
        assert r.headers["x-profile-version"] == str(calibrated["profile_version"]) == "1"
        profile = Profile.from_json(r.content)
        assert profile.model.params["k1"] == pytest.approx(-0.18, abs=0.01)
        for map_type in ("float32", "fixed16"):
            r = http.get("/cameras/line3-cam1/maps", params={"alpha": 0, "map_type": map_type})
            assert r.status_code == 200
            got = npz(r.content)
            want = build_maps(
                profile.intrinsics, profile.model, profile.image_size, alpha=0.0, map_type=map_type
            )  # type: ignore[arg-type]
            np.testing.assert_array_equal(got["map1"], want.map1)
            np.testing.assert_array_equal(got["map2"], want.map2)
            np.testing.assert_array_equal(got["camera_matrix"], want.camera_matrix)
            again = http.get(
                "/cameras/line3-cam1/maps",
                params={"alpha": 0, "map_type": map_type},
                headers={"If-None-Match": r.headers["etag"]},
            )
            assert again.status_code == 304 and again.content == b""
        # a corrected image equals cv2.remap in this process with the same tables
        raw = boards.board_image(1)
        _, body = cv2.imencode(".png", raw)
        r = http.post(
            "/cameras/line3-cam1/undistort",
            content=body.tobytes(),
            headers={"Content-Type": "image/png"},
        )
        assert r.status_code == 200 and r.headers["x-profile-version"] == "1"
        t = build_maps(profile.intrinsics, profile.model, profile.image_size)
        want_img = cv2.remap(raw, t.map1, t.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        np.testing.assert_array_equal(
            cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_UNCHANGED), want_img
        )
        # points round trip
        pts = [[12.5, 30.0], [320.0, 240.0], [630.0, 470.0]]
        und = http.post("/cameras/line3-cam1/undistort-points", json={"points": pts}).json()
        back = http.post(
            "/cameras/line3-cam1/distort-points", json={"points": und["points"]}
        ).json()
        np.testing.assert_allclose(back["points"], pts, atol=1e-6)
        assert und["valid"] == back["valid"] == [True, True, True]
        metrics = http.get("/metrics").text
        assert 'route="/cameras/{camera_id}/maps",status="304"' in metrics


def test_client_maps_revalidate_and_survive_a_restart(
    server: Server, calibrated: dict[str, Any], tmp_path: Path
) -> None:
    with UndistortClient(server.url, cache_dir=tmp_path) as client:
        map1, map2, P, roi = client.maps("line3-cam1", *boards.SIZE)
        assert map1.dtype == np.int16 and map1.shape == (boards.SIZE[1], boards.SIZE[0], 2)
        assert map2.dtype == np.uint16 and P.shape == (3, 3) and len(roi) == 4
        client.maps("line3-cam1", *boards.SIZE)
        assert client.downloads == 1
    with UndistortClient(server.url, cache_dir=tmp_path) as restarted:  # a new line process
        again = restarted.maps("line3-cam1", *boards.SIZE)
        assert restarted.downloads == 0
        np.testing.assert_array_equal(again[0], map1)
        raw = boards.board_image(2)
        corrected = cv2.remap(raw, again[0], again[1], cv2.INTER_LINEAR)
        assert corrected.shape == raw.shape


def test_client_points_images_and_errors(server: Server, calibrated: dict[str, Any]) -> None:
    with UndistortClient(server.url) as client:
        und, valid = client.undistort_points("line3-cam1", [[100.0, 100.0]])
        assert valid[0] and np.isfinite(und[0]).all()
        back, ok = client.distort_points("line3-cam1", und[:1])
        np.testing.assert_allclose(back, [[100.0, 100.0]], atol=1e-6)
        assert ok.tolist() == [True]
        _, body = cv2.imencode(".png", boards.board_image(0))
        out = client.undistort_image("line3-cam1", body.tobytes(), content_type="image/png")
        assert cv2.imdecode(np.frombuffer(out, np.uint8), cv2.IMREAD_UNCHANGED).shape == (480, 640)
        with pytest.raises(UndistortError) as err:
            client.maps("nope", 640, 480)
        assert (err.value.status, err.value.code) == (404, "not_found")


def test_client_calibrate_reports_progress(
    server: Server, board_images: list[tuple[str, bytes]]
) -> None:
    """A job of well under a second (its detections are stored) still shows its stages with
    the default poll interval: the first polls come quickly, each change is reported once."""
    seen: list[dict[str, Any]] = []
    with UndistortClient(server.url) as client:
        client.create_camera("client-cam")
        job = client.calibrate(
            "client-cam", board_images, "9x6", 1.0, model="r2r4", progress=seen.append
        )
        assert job["status"] == "succeeded" and job["profile_version"] == 1
        fractions = [p["fraction"] for p in seen]
        assert fractions[-1] == 1.0
        assert any(0.0 < f < 1.0 for f in fractions), seen  # not only 0 % and 100 %
        assert fractions == sorted(fractions)
        assert all(a != b for a, b in itertools.pairwise(seen))
        blank = cv2.imencode(".png", np.full((480, 640), 255, np.uint8))[1].tobytes()
        with pytest.raises(CalibrationFailedError, match="need at least 3") as failed:
            client.calibrate(
                "client-cam",
                [(f"a{i}.png", blank) for i in range(3)],
                "9x6",
                1.0,
                model="r2r4",
                poll=0.1,
            )
        # the job's own words, not an HTTP status: the poll that saw it was a 200
        assert str(failed.value).startswith(f"calibration {failed.value.job['id']} failed: ")
        head = (
            str(failed.value).split(":")[0].replace(failed.value.job["id"], "")
        )  # a uuid may hold 200
        assert "200" not in head


def test_client_verify_answered_at_once_or_polled(
    server: Server, calibrated: dict[str, Any], board_images: list[tuple[str, bytes]]
) -> None:
    """Three boards are answered at once (201), six queued (202) and polled to the end; both
    return the stored check, whose verdict (the model rule: three boards are enough to
    tell) and RMS are calib.checks.verify's on the served profile."""
    board = ChessboardTarget(boards.PATTERN, 1.0)
    seen: list[dict[str, Any]] = []
    with UndistortClient(server.url) as client, server.client() as http:
        profile = Profile.from_json(http.get("/cameras/line3-cam1/profile").content)
        for n in (3, 6):
            check = client.verify(
                "line3-cam1", board_images[:n], "9x6", 1.0, progress=seen.append, poll=0.1
            )
            decoded = [(name, decode_image(data, name)) for name, data in board_images[:n]]
            ref = verify_detections(profile, detect_images(decoded, board), board)
            assert check["verdict"] == ref.verdict == "pass"
            assert check["rms"] == pytest.approx(ref.rms, rel=1e-9)
            assert set(check["per_view_rms"]) == {name for name, _ in board_images[:n]}
        assert seen and seen[-1]["fraction"] == 1.0  # only the queued one had progress
        listed = http.get("/cameras/line3-cam1/verifications").json()
        assert listed[0] == check
        blank = cv2.imencode(".png", np.full((480, 640), 255, np.uint8))[1].tobytes()
        with pytest.raises(VerificationFailedError, match="none of the images"):
            client.verify(
                "line3-cam1", [(f"a{i}.png", blank) for i in range(6)], "9x6", 1.0, poll=0.1
            )
        with pytest.raises(UndistortError) as err:
            client.verify("line3-cam1", [(f"a{i}.png", blank) for i in range(51)], "9x6", 1.0)
        assert (err.value.status, err.value.code) == (413, "too_large")


def test_killed_servers_job_is_taken_over_by_the_restarted_server(
    tmp_path: Path, board_images: list[tuple[str, bytes]]
) -> None:
    env = {"UNDISTORT_JOB_WORKERS": "1"}
    with serving(tmp_path, env) as first:
        with first.client() as http:
            http.post("/cameras", json={"id": "cam"})
            files = [("images", (n, b, "image/png")) for n, b in board_images]
            cid = http.post(
                "/cameras/cam/calibrations", files=files, data={**FORM, "model": "all"}
            ).json()["calibration_id"]
            wait_for(
                lambda: http.get(f"/calibrations/{cid}").json()["status"] == "running",
                60,
                "the job to run",
            )
        os.kill(first.proc.pid, signal.SIGKILL)
        first.proc.wait(10)
    with serving(tmp_path, env) as second, second.client() as http:
        # the dead server's process is gone: the new one takes its job over at once
        done = wait_job(http.get, cid, timeout=300)
        assert done["status"] == "succeeded", done["error"]
        assert done["profile_version"] == 1 and done["attempts"] == 2
        # from its inputs as uploaded: the bytes, by sha256
        assert [d["sha256"] for d in done["detections"]] == [
            hashlib.sha256(b).hexdigest() for _, b in board_images
        ]
        assert http.get("/cameras/cam").json()["versions"] == 1  # one, not two


@pytest.mark.postgres
def test_two_servers_share_one_postgres_database(
    tmp_path: Path, pg_url: str, board_images: list[tuple[str, bytes]]
) -> None:
    env = {"UNDISTORT_DATABASE_URL": pg_url, "UNDISTORT_JOB_WORKERS": "1"}
    a = start_server(tmp_path / "a", env)
    b = start_server(tmp_path / "b", env, workers=2)
    try:
        with a.client() as ha, b.client() as hb:
            assert ha.post("/cameras", json={"id": "shared"}).status_code == 201
            assert hb.get("/cameras/shared").status_code == 200
            files = [("images", (n, bb, "image/png")) for n, bb in board_images]
            # one calibration on each server at once (b runs 2 HTTP workers)
            ca = ha.post("/cameras/shared/calibrations", files=files, data=FORM).json()
            cb = hb.post("/cameras/shared/calibrations", files=files, data=FORM).json()
            ja = wait_job(hb.get, ca["calibration_id"])  # each polled on the other server
            jb = wait_job(ha.get, cb["calibration_id"])
            assert ja["status"] == jb["status"] == "succeeded", (ja["error"], jb["error"])
            assert sorted([ja["profile_version"], jb["profile_version"]]) == [1, 2]
            versions = hb.get("/cameras/shared/profile/versions").json()
            assert [v["version"] for v in versions] == [1, 2] and versions[1]["active"]
            ra = ha.get("/cameras/shared/maps", params={"map_type": "fixed16"})
            rb = hb.get("/cameras/shared/maps", params={"map_type": "fixed16"})
            assert ra.status_code == rb.status_code == 200
            assert ra.headers["etag"] == rb.headers["etag"] and ra.content == rb.content
            assert (
                hb.get(
                    "/cameras/shared/maps",
                    params={"map_type": "fixed16"},
                    headers={"If-None-Match": ra.headers["etag"]},
                ).status_code
                == 304
            )
            assert (
                ha.get("/cameras/shared/profile").content
                == hb.get("/cameras/shared/profile").content
            )
    finally:
        a.stop()
        b.stop()


def test_serve_refuses_bad_workers() -> None:
    from service.cli import main

    with pytest.raises(SystemExit):
        main(["serve", "--workers", "0"])


def test_healthz_over_http(server: Server) -> None:
    assert httpx.get(f"{server.url}/healthz").json() == {"status": "ok"}
