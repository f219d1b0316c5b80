"""The quality gate through the service: a failed fit ends ``rejected``, never goes live.

Each case runs a real app (its worker process pool, its database) on real or
simulated inputs and checks the job's verdict and that the camera's active
profile did not change; the version of a rejected job is stored for inspection
and activates only with ``force``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from calib.camera import Intrinsics
from calib.models import make_model
from calib.points import project_points
from calib.targets import board_points
from calib.targets.pointsfile import points_file, zhang_views
from service.main import create_app
from tests.support import boards
from tests.support.server import wait_for
from tests.support.service import assert_error, files, make_settings, wait_job

CAM = "gate-cam"


def _client(tmp_path: Path, **overrides: Any) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings(tmp_path, **overrides))) as c:
        assert c.post("/cameras", json={"id": CAM}).status_code == 201
        r = c.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json())
        assert r.status_code == 201
        yield c


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    yield from _client(tmp_path)


def _active(client: TestClient) -> int:
    return int(client.get(f"/cameras/{CAM}").json()["active_version"])


def _calibrate(client: TestClient, data: dict[str, str], **upload: Any) -> dict[str, Any]:
    r = client.post(f"/cameras/{CAM}/calibrations", data=data, **upload)
    assert r.status_code == 202, r.text
    return wait_job(client.get, r.json()["calibration_id"], timeout=300)


def _assert_rejected(client: TestClient, job: dict[str, Any], *checks: str) -> None:
    assert job["status"] == "rejected", job.get("error")
    assert job["verdict"]["status"] == "fail"
    failed = {r["check"] for r in job["verdict"]["reasons"] if r["level"] == "fail"}
    assert set(checks) <= failed, failed
    for reason in job["verdict"]["reasons"]:
        assert reason["message"] and reason["level"] in ("warn", "fail")
    assert job["error"].startswith("quality gate: fail")
    assert _active(client) == 1  # the line keeps its profile
    version = job["profile_version"]
    assert version == 2  # stored for inspection ...
    stored = client.get(f"/cameras/{CAM}/profile", params={"version": version}).json()
    assert stored["quality"]["verdict"]["status"] == "fail"
    r = client.post(f"/cameras/{CAM}/profile/activate", json={"version": version})
    assert_error(r, 409, "conflict", "force")  # ... not served
    assert _active(client) == 1


def _left(shared_data: Path) -> list[tuple[str, bytes]]:
    paths = sorted((shared_data / "opencv-left").glob("left*.jpg"))
    return [(p.name, p.read_bytes()) for p in paths]


@pytest.mark.realdata
def test_wrong_pattern_size_on_real_images_is_rejected(client, shared_data) -> None:
    # OpenCV's left boards have 9x6 inner corners; 7x5 finds a wrong sub-grid.
    job = _calibrate(
        client, {"pattern": "7x5", "square_size": "1"}, files=files(_left(shared_data))
    )
    _assert_rejected(client, job, "rms")
    page = client.get(f"/ui/cameras/{CAM}").text  # the web page shows it in colour
    assert 'class="verdict-fail"' in page and "inlier RMS" in page
    # force serves it (an operator's explicit decision), and the metric counted it
    r = client.post(
        f"/cameras/{CAM}/profile/activate", json={"version": job["profile_version"], "force": True}
    )
    assert r.status_code == 200 and _active(client) == 2
    # The job's end is stored before the runner's callback counts it: wait (bounded) until
    # it has, then both counters must say exactly one.
    wait_for(
        lambda: "undistort_calibration_verdicts_total{" in client.get("/metrics").text,
        30,
        "the runner to count the rejected job's verdict",
    )
    metrics = client.get("/metrics").text
    assert 'undistort_calibration_verdicts_total{verdict="fail"} 1.0' in metrics
    assert 'undistort_calibration_jobs_total{event="rejected"} 1.0' in metrics


@pytest.mark.realdata
def test_duplicated_images_are_rejected(client, shared_data) -> None:
    left01 = _left(shared_data)[0][1]
    job = _calibrate(
        client,
        {"pattern": "9x6", "square_size": "1"},
        files=files([(f"copy{i}.jpg", left01) for i in range(3)]),
    )
    _assert_rejected(client, job, "distinct_poses")
    assert "duplicate_images" in {r["check"] for r in job["verdict"]["reasons"]}


@pytest.mark.realdata
def test_one_picture_in_three_encodings_is_one_image(client, shared_data) -> None:
    # Different bytes (PNG at two compression levels, BMP), the same pixels: the gate's
    # duplicate check compares pictures (calib.targets.images.image_digest), not files,
    # as the CLI does.
    image = cv2.imdecode(np.frombuffer(_left(shared_data)[0][1], np.uint8), cv2.IMREAD_GRAYSCALE)
    encoded = [
        ("a.png", cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])[1].tobytes()),
        ("b.png", cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 9])[1].tobytes()),
        ("c.bmp", cv2.imencode(".bmp", image)[1].tobytes()),
    ]
    assert len({data for _, data in encoded}) == 3
    job = _calibrate(client, {"pattern": "9x6", "square_size": "1"}, files=files(encoded))
    _assert_rejected(client, job, "distinct_poses")
    assert "duplicate_images" in {r["check"] for r in job["verdict"]["reasons"]}


@pytest.mark.realdata
def test_a_single_pose_is_rejected(client, shared_data) -> None:
    # Four different files (pixel noise) of one pose: different hashes, same corners.
    image = cv2.imdecode(np.frombuffer(_left(shared_data)[0][1], np.uint8), cv2.IMREAD_GRAYSCALE)
    rng = np.random.default_rng(1)
    shots = []
    for i in range(4):
        noisy = np.clip(image + rng.normal(0, 2.0, image.shape), 0, 255).astype(np.uint8)
        shots.append((f"shot{i}.png", cv2.imencode(".png", noisy)[1].tobytes()))
    job = _calibrate(client, {"pattern": "9x6", "square_size": "1"}, files=files(shots))
    _assert_rejected(client, job, "distinct_poses")
    assert "duplicate_views" in {r["check"] for r in job["verdict"]["reasons"]}


def _near_planar_points(tilt_deg: float) -> bytes:
    """Eight simulated views of a 9x6 board all within ``tilt_deg`` of the image plane."""
    rng = np.random.default_rng(0)
    K = Intrinsics(560.0, 0.0, 560.0, 319.5, 239.5)
    lens = make_model("r2r4", {"k1": -0.25, "k2": 0.08})
    obj = board_points((9, 6), 25.0)
    views = []
    for i in range(8):
        axis = rng.normal(size=2)
        angle = np.radians(tilt_deg) * rng.uniform(0.5, 1.0) / np.linalg.norm(axis)
        rvec = np.array([axis[0] * angle, axis[1] * angle, rng.uniform(-0.3, 0.3)])
        t = np.array([-100 + rng.uniform(-60, 60), -62 + rng.uniform(-40, 40), 450.0])
        pix = project_points(obj, rvec, t, K, lens) + rng.normal(0, 0.2, (len(obj), 2))
        views.append((f"v{i}", pix))
    return points_file((640, 480), obj, views).to_json().encode()


def test_a_near_planar_pose_set_is_rejected(client) -> None:
    job = _calibrate(
        client, {}, files={"points": ("planar.json", _near_planar_points(4.0), "application/json")}
    )
    _assert_rejected(client, job, "tilt", "focal_std")


def test_a_non_converged_fit_is_rejected(tmp_path) -> None:
    # 3 evaluations cannot converge from Zhang's initial estimate.
    for client in _client(tmp_path, calibration_max_evaluations=3):
        job = _calibrate(
            client,
            {"pattern": "9x6", "square_size": "1"},
            files=files(boards.board_pngs()),
        )
        _assert_rejected(client, job, "converged")
        assert job["options"]["max_nfev"] == 3


@pytest.mark.realdata
def test_opencv_left_images_pass_and_go_live(client, shared_data) -> None:
    job = _calibrate(
        client, {"pattern": "9x6", "square_size": "1"}, files=files(_left(shared_data))
    )
    assert job["status"] == "succeeded", job.get("error")
    # every rejected corner lies on a board's border: the gate says so (a warn goes live)
    assert job["verdict"]["status"] == "warn", job["verdict"]
    checks = {r["check"] for r in job["verdict"]["reasons"]}
    # and one view's first column is displaced as a whole (row_column_structure, 4.6x)
    assert (
        {"systematic_rejection", "row_column_structure"}
        <= checks
        <= {
            "systematic_rejection",
            "border_structure",
            "row_column_structure",
        }
    )
    assert _active(client) == 2
    result = job["result"]
    assert 0 < result["n_outliers"] == len(result["outliers"])
    assert result["rms"] < result["rms_all"]
    assert "residuals" not in result and "image_points" not in result  # the JSON stays small
    full = client.get(f"/calibrations/{job['id']}", params={"arrays": "true"}).json()["result"]
    assert len(full["image_points"]) == len(full["residuals"]) == len(full["outlier"]) == 702
    assert sum(full["outlier"]) == result["n_outliers"]
    profile = client.get(f"/cameras/{CAM}/profile").json()
    assert profile["quality"]["verdict"]["status"] == "warn"
    assert profile["quality"]["n_outliers"] == result["n_outliers"]


@pytest.mark.realdata
def test_zhang_data_passes(client, shared_data) -> None:
    doc = zhang_views(shared_data / "zhang").to_json().encode()
    job = _calibrate(
        client, {"model": "all"}, files={"points": ("zhang.json", doc, "application/json")}
    )
    assert job["status"] == "succeeded", job.get("error")
    assert job["verdict"]["status"] == "pass", job["verdict"]
    assert _active(client) == 2


def test_fix_and_rejection_flags_reach_the_fit(client) -> None:
    job = _calibrate(
        client,
        {
            "pattern": "9x6",
            "square_size": "1",
            "fix": "skew,principal-point",
            "outlier_rejection": "false",
        },
        files=files(boards.board_pngs()),
    )
    assert job["status"] in ("succeeded", "rejected"), job.get("error")
    result = job["result"]
    assert result["intrinsics"]["gamma"] == 0.0
    assert (result["intrinsics"]["u0"], result["intrinsics"]["v0"]) == (319.5, 239.5)
    assert result["fixed"] == ["gamma", "u0", "v0"] and result["n_outliers"] == 0
    r = client.post(
        f"/cameras/{CAM}/calibrations",
        data={"pattern": "9x6", "square_size": "1", "fix": "skew,focal"},
        files=files(boards.board_pngs()[:3]),
    )
    assert_error(r, 422, "invalid_input", "focal")
