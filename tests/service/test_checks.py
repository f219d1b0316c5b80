"""The check routes in-process: uncertainty, verify (stored, counted) and version diffs.

References are the library calls the routes wrap (calib.checks.uncertainty,
calib.checks.verify, calib.checks.diff) on the same profiles; the tests check validation,
storage, the JSON error shape and that failed requests store nothing.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from calib.calibration.results import result_from_dict
from calib.checks.diff import projection_diff
from calib.checks.uncertainty import candidate_profiles, model_error, uncertainty_grid
from calib.profiles import Profile
from calib.targets.pointsfile import points_file
from service.store import Store
from tests.support import boards
from tests.support.service import assert_error, files, store_of, wait_job

_fitted = boards.fitted_profile


def _points_json(noise: float = 0.2, views: int = 2, seed: int = 1, intrinsics=None) -> bytes:
    cam = boards.camera()
    if intrinsics is not None:
        cam = type(cam)(
            intrinsics, cam.model, cam.rvecs, cam.tvecs, cam.object_points, cam.image_size
        )
    vs = cam.views(noise, np.random.default_rng(seed) if noise else None)[:views]
    doc = points_file(cam.image_size, cam.object_points, [(v.name, v.image_points) for v in vs])
    return doc.to_json().encode()


@pytest.fixture
def fitted(client: TestClient, camera: str) -> str:
    """CAM with version 1 the true profile and version 2 (active) a calibrated one."""
    assert client.put(f"/cameras/{camera}/profile", content=_fitted().to_json()).status_code == 201
    return camera


def test_uncertainty_grid_matches_the_library(client: TestClient, fitted: str) -> None:
    r = client.get(f"/cameras/{fitted}/uncertainty", params={"grid": "9x7"})
    assert r.status_code == 200, r.text
    body = r.json()
    expected = uncertainty_grid(_fitted(), (9, 7))
    assert body["version"] == 2 and body["grid"] == [9, 7] and body["size"] == [640, 480]
    np.testing.assert_allclose(body["sigma"], expected.sigma.ravel(), rtol=1e-12)
    assert body["median_covered"] < body["max"]
    big = client.get(
        f"/cameras/{fitted}/uncertainty", params={"grid": "9x7", "width": 1280, "height": 960}
    )
    assert big.json()["size"] == [1280, 960]


def test_uncertainty_shows_the_model_error_beside_the_noise(
    client: TestClient, fitted: str
) -> None:
    # An imported version (version 2 here) has no candidate fits: not measured, and says so.
    imported = client.get(f"/cameras/{fitted}/uncertainty", params={"grid": "4x4"}).json()
    assert imported["model_error"]["measured"] is False
    assert imported["model_error"]["text"] == "not measured (no candidate fits)"
    # A model=all calibration: the candidates its job kept. Reference: the library's model
    # error of the job's full result.
    r = client.post(
        f"/cameras/{fitted}/calibrations",
        data={"model": "all"},
        files={"points": ("p.json", _points_json(0.2, views=6, seed=3), "application/json")},
    )
    assert r.status_code == 202, r.text
    job = wait_job(client.get, r.json()["calibration_id"], timeout=300)
    assert job["status"] == "succeeded", job
    version = client.get(f"/cameras/{fitted}").json()["active_version"]
    full = client.get(f"/calibrations/{job['id']}", params={"arrays": "true"}).json()["result"]
    record = store_of(client).get_profile(fitted, version)
    profile = Profile.from_json(record.document)
    expected = model_error(profile, candidate_profiles(profile, result_from_dict(full)))
    assert expected.measured
    body = client.get(
        f"/cameras/{fitted}/uncertainty", params={"grid": "9x7", "version": version}
    ).json()
    assert body["model_error"] == json.loads(json.dumps(expected.to_dict()))
    assert body["max_covered"] is not None  # beside the noise-only figures


def test_uncertainty_errors(client: TestClient, fitted: str, unchanged: None) -> None:
    # version 1 was imported without a covariance
    assert_error(
        client.get(f"/cameras/{fitted}/uncertainty?version=1"), 422, "invalid_input", "covariance"
    )
    assert_error(
        client.get(f"/cameras/{fitted}/uncertainty?grid=1x9"), 422, "invalid_input", "grid"
    )
    assert_error(
        client.get(f"/cameras/{fitted}/uncertainty?grid=999x9"), 422, "invalid_input", "256"
    )
    assert_error(client.get(f"/cameras/{fitted}/uncertainty?grid=abc"), 422, "invalid_input")
    assert_error(
        client.get(f"/cameras/{fitted}/uncertainty?width=100"), 422, "invalid_input", "height"
    )
    assert_error(client.get(f"/cameras/{fitted}/uncertainty?version=9"), 404, "not_found", "9")
    assert_error(client.get("/cameras/nobody/uncertainty"), 404, "not_found", "nobody")


def test_verify_points_stores_lists_and_counts(client: TestClient, fitted: str) -> None:
    r = client.post(
        f"/cameras/{fitted}/verify",
        files={"points": ("p.json", _points_json(views=4), "application/json")},
    )
    assert r.status_code == 201, r.text
    good = r.json()
    # a calibrated profile: the model rule, which needs no threshold
    assert good["verdict"] == "pass" and good["profile_version"] == 2, good["reason"]
    assert good["rule"] == "model" and good["max_rms_px"] is None
    assert good["drift"]["dof"] == 2 * 4 * 54 - 6 * 4 - 2 * good["set_aside"]
    assert good["input_kind"] == "points" and len(good["per_view_rms"]) == 4
    K = boards.K_TRUE
    zoomed = type(K)(K.alpha * 1.1, 0.0, K.beta * 1.1, K.u0, K.v0)  # refocused by 10 %
    r = client.post(
        f"/cameras/{fitted}/verify",
        files={"points": ("p.json", _points_json(0.0, intrinsics=zoomed), "application/json")},
        data={"max_rms_px": "0.3", "version": "1"},
    )
    bad = r.json()
    assert r.status_code == 201 and bad["verdict"] == "fail" and bad["profile_version"] == 1
    assert bad["rms"] > 0.3 and bad["max_rms_px"] == 0.3 and bad["rule"] == "max_rms"
    listed = client.get(f"/cameras/{fitted}/verifications").json()
    assert [v["id"] for v in listed] == [bad["id"], good["id"]]  # newest first
    metrics = client.get("/metrics").text
    assert 'undistort_verifications_total{verdict="pass"} 1.0' in metrics
    assert 'undistort_verifications_total{verdict="fail"} 1.0' in metrics


def test_verify_images_through_detection(
    client: TestClient, fitted: str, board_images: list[tuple[str, bytes]]
) -> None:
    r = client.post(
        f"/cameras/{fitted}/verify",
        files=files(board_images[:2]),
        data={"pattern": "9x6", "square_size": "1"},
    )
    assert r.status_code == 201, r.text
    # two boards are too few for the model rule to tell
    assert r.json()["verdict"] == "inconclusive" and r.json()["input_kind"] == "images"
    assert (
        'undistort_verifications_total{verdict="inconclusive"} 1.0' in client.get("/metrics").text
    )


def test_verify_bad_input_stores_nothing(
    client: TestClient, fitted: str, board_images: list[tuple[str, bytes]], unchanged: None
) -> None:
    url = f"/cameras/{fitted}/verify"
    assert_error(client.post(url, data={"pattern": "9x6"}), 422, "invalid_input", "either")
    # over the bound of a queued one (6 images would be queued: tests/service/test_verify_jobs.py)
    many = files((board_images * 9)[:51])
    assert_error(
        client.post(url, files=many, data={"pattern": "9x6", "square_size": "1"}),
        413,
        "too_large",
        "51 images",
        "limit of 50",
        "UNDISTORT_VERIFY_MAX_IMAGES",
    )
    assert_error(client.post(url, files=files(board_images[:1])), 422, "invalid_input", "pattern")
    r = client.post(
        url,
        files=files(board_images[:1]),
        data={"pattern": "9x6", "square_size": "1", "max_rms_px": "-1"},
    )
    assert r.status_code == 422
    two = [("points", ("p.json", _points_json(), "application/json"))] * 2
    assert_error(client.post(url, files=two), 422, "invalid_input", "one 'points' file, got 2")
    junk = {"points": ("p.json", b"{not json", "application/json")}
    assert_error(client.post(url, files=junk), 422, "invalid_input")
    blank = [("images", ("blank.png", _blank_png(), "image/png"))]
    assert_error(
        client.post(url, files=blank, data={"pattern": "9x6", "square_size": "1"}),
        422,
        "invalid_input",
        "none of the images",
    )
    assert client.get(f"/cameras/{fitted}/verifications").json() == []


def _blank_png() -> bytes:
    import cv2

    return cv2.imencode(".png", np.full((480, 640), 128, np.uint8))[1].tobytes()


def test_diff_of_versions(client: TestClient, fitted: str) -> None:
    r = client.get(f"/cameras/{fitted}/diff", params={"grid": "11x9"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["from_version"], body["to_version"]) == (1, 2)  # 2 replaced 1
    expected = projection_diff(boards.true_profile(), _fitted(), grid=(11, 9))
    assert body["median"] == pytest.approx(expected.stats()["median"], rel=1e-12)
    assert body["fit_region"] == "image"  # the true profile carries no coverage
    same = client.get(f"/cameras/{fitted}/diff", params={"from": 2, "to": 2}).json()
    assert same["max"] < 1e-9
    versions = client.get(f"/cameras/{fitted}/profile/versions").json()
    assert [v["previous_version"] for v in versions] == [None, 1]


def test_diff_errors(client: TestClient, fitted: str, unchanged: None) -> None:
    assert_error(client.get(f"/cameras/{fitted}/diff?to=1"), 404, "not_found", "from")
    assert_error(client.get(f"/cameras/{fitted}/diff?from=7"), 404, "not_found", "7")
    assert_error(client.get(f"/cameras/{fitted}/diff?grid=2x300"), 422, "invalid_input", "grid")
    assert_error(client.get(f"/cameras/{fitted}/diff?from=0"), 422, "invalid_input")


def test_store_keeps_checks_per_camera(store: Store) -> None:
    store.create_camera("a")
    store.add_profile_version("a", _fitted().to_json(), "import")
    result = {"verdict": "pass", "rms": 0.1, "max_rms_px": 1.0, "views": []}
    first = store.add_verification("a", 1, "points", result)
    assert store.list_verifications("a") == [first]
    assert json.loads(json.dumps(first.result)) == result
    store.delete_camera("a")
    store.create_camera("a")
    assert store.list_verifications("a") == []


def test_camera_page_lists_checks_and_version_changes(client: TestClient, fitted: str) -> None:
    points = {"points": ("p.json", _points_json(), "application/json")}
    check = client.post(f"/cameras/{fitted}/verify", files=points).json()
    page = client.get(f"/ui/cameras/{fitted}").text
    # two views are too few for the model rule to decide: the page says what the check said
    assert check["verdict"] == "inconclusive", check
    assert f'id="check-{check["id"]}"' in page and "<strong>inconclusive</strong>" in page
    expected = projection_diff(boards.true_profile(), _fitted()).stats()
    assert 'id="change-2"' in page and f"{expected['median']:.3g} px" in page
    heatmap = client.get(f"/cameras/{fitted}/diff/heatmap", params={"from": 1, "to": 2})
    assert heatmap.status_code == 200 and heatmap.content.startswith(b"\x89PNG")
    assert heatmap.headers["x-diff-versions"] == "1->2"
    # the page's heatmap is that one (an attribute's "&" is written "&amp;" in HTML)
    assert f'src="/cameras/{fitted}/diff/heatmap?from=1&amp;to=2"' in page


def test_a_check_stored_before_the_model_rule_reads_as_max_rms(
    client: TestClient, fitted: str
) -> None:
    # a record as the service stored them before rule, reason and drift existed
    old = {
        "verdict": "fail",
        "rms": 0.37,
        "max_rms_px": 0.3,
        "worst": {"view": "a", "index": 3, "px": 1.2},
        "per_view_rms": {"a": 0.37},
        "image_size": [640, 480],
        "views": [],
    }
    stored = store_of(client).add_verification(fitted, 2, "points", old)
    body = client.get(f"/cameras/{fitted}/verifications/{stored.id}").json()["verification"]
    assert (body["rule"], body["max_rms_px"], body["verdict"]) == ("max_rms", 0.3, "fail")
    assert body["drift"] is None and body["set_aside"] == 0
    page = client.get(f"/ui/cameras/{fitted}")
    assert page.status_code == 200 and f'id="check-{stored.id}"' in page.text
