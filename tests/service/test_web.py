"""The web pages, the report route and ``undistort report``, in-process."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from calib.calibration import ModelComparison, calibrate_images
from calib.models import make_model
from calib.profiles import Profile
from calib.report import make_report
from calib.targets import ChessboardTarget, decode_image
from service.cli import main
from tests.service.test_checks import _points_json
from tests.support import boards
from tests.support.service import assert_error, make_settings, wait_job

CAM = "line3-cam1"
SECTIONS = [
    "radial",
    "lines",
    "residual_vectors",
    "residual_stats",
    "residual_structure",
    "coverage",
    "tables",
    "image",
    "uncertainty",
]


@pytest.fixture
def imported(client: TestClient) -> TestClient:
    """A camera with one imported profile (the true lens of the boards)."""
    client.post("/cameras", json={"id": CAM, "description": "line 3 <left>"})
    r = client.put(f"/cameras/{CAM}/profile", content=boards.true_profile().to_json())
    assert r.status_code == 201, r.text
    return client


def _figure_ids(page: str) -> list[str]:
    return re.findall(r'<section id="([a-z_]+)">', page)


def test_cameras_page_lists_active_version_model_and_rms(imported: TestClient) -> None:
    imported.post("/cameras", json={"id": "spare"})
    r = imported.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    page = r.text
    row = re.search(rf'<tr><td><a href="/ui/cameras/{CAM}">{CAM}</a></td>(.*?)</tr>', page)
    assert row is not None
    cells = re.findall(r"<td[^>]*>(.*?)</td>", row.group(1))
    made = imported.get(f"/cameras/{CAM}/profile/versions").json()[0]["created_at"]
    # imported: no RMS, no verdict of the gate; when it was made; no drift check yet
    when = made[:16].replace("T", " ")
    assert cells == ["line 3 &lt;left&gt;", "1", "r2r4", "–", "–", when, "none", "1"]
    assert '<a href="/ui/cameras/spare">spare</a></td><td></td><td>–</td>' in page
    assert 'id="new-camera"' in page


def test_camera_page_has_versions_report_maps_and_upload_form(imported: TestClient) -> None:
    other = Profile(boards.K_TRUE, make_model("r2r4", {"k1": -0.1, "k2": 0.0}), boards.SIZE)
    imported.put(f"/cameras/{CAM}/profile", content=other.to_json())
    page = imported.get(f"/ui/cameras/{CAM}").text
    assert '<tr class="active" id="version-2">' in page
    assert 'data-activate="1"' in page and 'data-activate="2"' not in page
    assert f'href="/cameras/{CAM}/maps?version=1&amp;map_type=fixed16&amp;alpha=0"' in page or (
        f'href="/cameras/{CAM}/maps?version=1&map_type=fixed16&alpha=0"' in page
    )
    assert f'<iframe class="report" src="/cameras/{CAM}/report?version=2"' in page
    assert 'id="upload"' in page and 'name="images"' in page and 'type="file"' in page
    # every target kind, and ChArUco's marker size and dictionary (OpenCV's names)
    for kind in ("chessboard", "charuco", "circles", "acircles"):
        assert f'<option value="{kind}">{kind}</option>' in page
    assert 'name="marker_size"' in page
    assert '<option value="DICT_5X5_100" selected>DICT_5X5_100</option>' in page
    assert '<option value="DICT_APRILTAG_36H11">' in page
    # the maps link downloads what the API serves
    maps = imported.get(f"/cameras/{CAM}/maps", params={"version": 1, "map_type": "fixed16"})
    assert maps.status_code == 200 and maps.headers["X-Profile-Version"] == "1"


def test_camera_page_of_unknown_camera_is_404(client: TestClient) -> None:
    assert_error(client.get("/ui/cameras/nope"), 404, "not_found")


def test_logout_button_only_when_the_service_has_tokens(tmp_path: Path) -> None:
    from service.main import create_app

    with TestClient(create_app(make_settings(tmp_path, api_tokens="s3cret"))) as c:
        assert 'action="/logout"' in c.get("/").text  # reads are open: no login needed
    with TestClient(create_app(make_settings(tmp_path))) as c:
        assert 'action="/logout"' not in c.get("/").text


def test_report_of_an_imported_profile(imported: TestClient) -> None:
    r = imported.get(f"/cameras/{CAM}/report")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "text/html; charset=utf-8"
    assert r.headers["X-Profile-Version"] == "1"
    assert _figure_ids(r.text) == ["radial", "lines", "tables"]
    assert "Not drawn" in r.text
    again = imported.get(f"/cameras/{CAM}/report", headers={"If-None-Match": r.headers["ETag"]})
    assert again.status_code == 304 and again.content == b""


def test_report_of_a_missing_version_is_404(imported: TestClient) -> None:
    assert_error(imported.get(f"/cameras/{CAM}/report", params={"version": 7}), 404, "not_found")
    assert_error(imported.get("/cameras/nope/report"), 404, "not_found")
    assert_error(
        imported.get(f"/cameras/{CAM}/report", params={"version": 0}), 422, "invalid_input"
    )


def test_report_of_a_calibration_draws_every_figure(client: TestClient) -> None:
    client.post("/cameras", json={"id": CAM})
    files = [("images", (n, d, "image/png")) for n, d in boards.board_pngs()]
    r = client.post(
        f"/cameras/{CAM}/calibrations",
        files=files,
        data={"pattern": "9x6", "square_size": "1.0", "model": "auto"},
    )
    job = wait_job(client.get, r.json()["calibration_id"])
    assert job["status"] == "succeeded", job["error"]
    page = client.get(f"/cameras/{CAM}/report").text
    assert _figure_ids(page) == SECTIONS
    assert "Not drawn" not in page
    for key in job["result"]["fits"]:
        assert f"</span>{key}</td>" in page
    assert "view0.png as taken" in page  # the first image with the board


def test_cli_report_from_profile_result_and_images(tmp_path: Path) -> None:
    pngs = boards.board_pngs()
    paths = []
    for name, data in pngs:
        (tmp_path / name).write_bytes(data)
        paths.append(str(tmp_path / name))
    images = [(p, decode_image(d, n)) for p, (n, d) in zip(paths, pngs, strict=True)]
    _, result = calibrate_images(images, ChessboardTarget(boards.PATTERN, boards.SQUARE), "all")
    assert isinstance(result, ModelComparison)
    profile = tmp_path / "cam.json"
    result.best.to_profile().save(profile)
    result_file = tmp_path / "result.json"
    result_file.write_text(json.dumps(result.to_dict(), allow_nan=False))
    out = tmp_path / "report.html"
    inputs = ["--result", str(result_file), "--pattern", "9x6", "--square", "1", "--images", *paths]
    code = main(["report", str(profile), *inputs, "-o", str(out)])
    assert code == 0
    page = out.read_text()
    assert _figure_ids(page) == SECTIONS
    # the same report the library draws from the same inputs
    expected = make_report(result.best.to_profile(), result=result)
    for row in expected.table("Model selection").rows:
        assert "".join(f"<td>{c.text}</td>" for c in row.cells[1:]) in page
    first_png = base64.b64decode(re.findall(r'base64,([^"]+)', page)[0])
    image = cv2.imdecode(np.frombuffer(first_png, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape[1] > 500


def test_cli_report_needs_pattern_with_images(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    profile = tmp_path / "cam.json"
    boards.true_profile().save(profile)
    assert main(["report", str(profile), "--images", "a.png", "-o", str(tmp_path / "r.html")]) == 2
    assert "--pattern" in capsys.readouterr().err
    assert not (tmp_path / "r.html").exists()


def test_rejected_and_failed_calibrations_stay_on_the_page(imported: TestClient) -> None:
    """Three copies of one board (the gate rejects the fit) and three blank images (the job
    fails): after a reload both jobs are listed with their state and error, the rejected
    version is marked and offers only a forced activation, the headline heatmap is not the
    rejected one, and the cameras page shows the last drift check."""
    other = Profile(boards.K_TRUE, make_model("r2r4", {"k1": -0.1, "k2": 0.0}), boards.SIZE)
    imported.put(f"/cameras/{CAM}/profile", content=other.to_json())  # version 2, active
    (_, data), blank = (
        boards.board_pngs()[0],
        cv2.imencode(".png", np.full((480, 640), 200, np.uint8))[1],
    )
    form = {"pattern": "9x6", "square_size": "1", "model": "r2r4"}
    ids = {}
    for kind, images in (
        ("rejected", [(f"copy{i}.png", data) for i in range(3)]),
        ("failed", [(f"blank{i}.png", blank.tobytes()) for i in range(3)]),
    ):
        uploads = [("images", (n, b, "image/png")) for n, b in images]
        r = imported.post(f"/cameras/{CAM}/calibrations", files=uploads, data=form)
        ids[kind] = wait_job(imported.get, r.json()["calibration_id"])
        assert ids[kind]["status"] == kind, ids[kind]
    page = imported.get(f"/ui/cameras/{CAM}").text
    for kind, job in ids.items():
        row = re.search(rf'<tr class="{kind}" id="job-{job["id"]}">(.*?)</tr>', page)
        assert row is not None, kind
    assert "need at least 3 images" in page  # the failed job's error
    versions = imported.get(f"/cameras/{CAM}/profile/versions").json()
    assert [v["rejected"] for v in versions] == [False, False, True]
    row3 = re.search(r'<tr id="version-3">(.*?)</tr>', page, re.S)
    assert row3 is not None and 'data-force="true"' in row3.group(1)
    assert ">activate anyway</button>" in row3.group(1)
    assert (
        'data-activate="1"' in page
        and 'data-force="true"' not in page.split('id="version-1"')[1].split("</tr>")[0]
    )
    # the headline heatmap: 1 -> 2, the newest change that went live, not 2 -> 3
    assert f'src="/cameras/{CAM}/diff/heatmap?from=1&amp;to=2"' in page
    assert re.search(r'id="change-3"><td>2 → 3 <span class="verdict-fail">\(rejected\)', page)
    # the cameras page: the last drift check
    points = {"points": ("p.json", _points_json(), "application/json")}
    check = imported.post(f"/cameras/{CAM}/verify", files=points).json()
    front = imported.get("/").text
    assert f'<span class="{check["verdict"]}">{check["verdict"]}</span>' in front
    assert "(v2, RMS" in front
