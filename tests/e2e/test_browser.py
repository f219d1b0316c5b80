"""The web pages in a real browser: the system's headless Chromium driven by Playwright.

The real server (``undistort serve`` on a free loopback port, SQLite in a
temporary directory) is started; a camera is created through the page's form,
synthetic checkerboards rendered by :mod:`calib.simulate` are uploaded through
the upload form, and the job is watched until it finishes. Every page must
load without a console error and every plot of the report must have rendered;
a screenshot of the report is kept in ``test-artifacts/report.png``.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from playwright.sync_api import Browser, FilePayload, Page, sync_playwright

from tests.support import boards
from tests.support.server import Server, start_server
from tests.support.service import ROOT

#: The system's Chromium (``make test`` installs Debian's package when run as root).
CHROMIUM = os.environ.get("UNDISTORT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ARTIFACTS = ROOT / "test-artifacts"
CAM = "e2e-cam"
#: A calibration of 6 images with every model fitted takes ~20 s here; the
#: machine is shared, so the job may wait for a worker.
JOB_TIMEOUT_MS = 300_000


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("e2e")
    srv = start_server(tmp, {"UNDISTORT_JOB_WORKERS": "1"})
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if not Path(CHROMIUM).is_file():
        # outside CI a skip that says what to install; in CI (tests/conftest.py) a failure
        pytest.skip(
            f"Chromium not found ({CHROMIUM}): install Debian's package with "
            "`apt-get install chromium` (as root, `make test` does it), or point "
            "UNDISTORT_CHROMIUM at a Chromium binary"
        )
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Console:
    """Console errors and uncaught exceptions of a page, with the URL they came from."""

    def __init__(self, page: Page) -> None:
        self.errors: list[str] = []
        page.on("console", self._console)
        page.on("pageerror", lambda exc: self.errors.append(f"{page.url}: uncaught {exc}"))
        page.on(
            "response",
            lambda r: self.errors.append(f"{r.url}: HTTP {r.status}") if r.status >= 400 else None,
        )

    def _console(self, msg: Any) -> None:
        if msg.type == "error":
            self.errors.append(f"{msg.location.get('url', '?')}: {msg.text}")


def _images_rendered(page: Page) -> list[dict[str, Any]]:
    result: list[dict[str, Any]] = page.eval_on_selector_all(
        "img",
        "imgs => imgs.map(i => ({alt: i.alt, complete: i.complete, width: i.naturalWidth}))",
    )
    return result


def test_upload_calibrate_and_read_the_report(server: Server, browser: Browser) -> None:
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    console = Console(page)

    # the cameras page, and a camera made with its form
    page.goto(server.url + "/")
    assert page.locator("h1").inner_text() == "Cameras"
    page.fill("#new-camera [name=id]", CAM)
    page.fill("#new-camera [name=description]", "browser test camera")
    with page.expect_navigation(url=f"**/ui/cameras/{CAM}"):
        page.click("#new-camera button[type=submit]")

    # upload rendered checkerboards and watch the job
    files: list[FilePayload] = [
        {"name": name, "mimeType": "image/png", "buffer": data}
        for name, data in boards.board_pngs()
    ]
    page.set_input_files("#upload [name=images]", files)
    page.fill("#upload [name=pattern]", "9x6")
    page.fill("#upload [name=square_size]", "1")
    page.select_option("#upload [name=model]", "auto")
    page.click("#upload button[type=submit]")
    page.wait_for_selector("#job-status.succeeded, #job-status.failed", timeout=JOB_TIMEOUT_MS)
    status = page.locator("#job-status").inner_text()
    assert status.startswith("succeeded: profile version 1"), status
    assert page.locator("#job-progress").get_attribute("value") == "1"
    assert page.locator("#job-images li").count() == len(files)
    # the quality gate's verdict of the job, as the job JSON has it
    (listed,) = httpx.get(f"{server.url}/cameras/{CAM}/calibrations", timeout=60).json()
    job = httpx.get(f"{server.url}/calibrations/{listed['id']}", timeout=60).json()
    verdict = job["verdict"]
    assert page.locator("#job-verdict-status").inner_text() == verdict["status"]
    shown = page.locator("#job-reasons li").all_inner_texts()
    assert shown == [f"{r['level']}: {r['message']}" for r in verdict["reasons"]]

    # the camera page now shows version 1, active, with its report and maps; the
    # report in its iframe is drawn on first request (seconds on a loaded machine), so
    # the navigation is waited for up to the DOM and the iframe's figure separately
    with page.expect_navigation(wait_until="domcontentloaded"):
        page.click("#job-done")
    assert "active" in page.locator("#version-1").inner_text()
    frame = page.frame_locator("iframe.report")
    frame.locator("#radial img").wait_for(timeout=120_000)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "camera.png"))
    maps_href = page.locator("#version-1 a", has_text="maps").get_attribute("href")
    assert maps_href is not None
    maps = httpx.get(server.url + maps_href, timeout=60)
    assert maps.status_code == 200 and maps.headers["X-Profile-Version"] == "1"

    # the cameras page lists it with its version, model and RMS
    page.goto(server.url + "/")
    cells = page.locator("#cameras tbody tr", has_text=CAM).locator("td").all_inner_texts()
    quality = httpx.get(f"{server.url}/cameras/{CAM}/profile", timeout=60).json()["quality"]
    version = httpx.get(f"{server.url}/cameras/{CAM}/profile/versions", timeout=60).json()[0]
    made = version["created_at"][:16].replace("T", " ")
    verdict = quality["verdict"]["status"]
    assert cells == [
        *[CAM, "browser test camera", "1", quality["fit"], f"{quality['rms']:.4f}"],
        *[verdict, made, "none", "1"],  # the gate's verdict, when it was made, no drift check
    ]
    page.screenshot(path=str(ARTIFACTS / "cameras.png"))

    # the report: every plot rendered; keep a screenshot
    page.goto(f"{server.url}/cameras/{CAM}/report")
    images = _images_rendered(page)
    # as many as the page holds figures (the report's figure list grows with features)
    html = httpx.get(f"{server.url}/cameras/{CAM}/report", timeout=120).text
    assert len(images) == html.count('src="data:image/png;base64,') >= 6, images
    assert all(i["complete"] and i["width"] > 0 for i in images), images
    page.screenshot(path=str(ARTIFACTS / "report.png"), full_page=True)
    assert (ARTIFACTS / "report.png").stat().st_size > 50_000

    assert console.errors == []


def test_a_rejected_job_shows_its_reasons(server: Server, browser: Browser) -> None:
    # three copies of one rendered board: the quality gate fails the fit (one pose)
    with httpx.Client(base_url=server.url, timeout=60) as client:
        client.post("/cameras", json={"id": "dup-cam"}).raise_for_status()
    page = browser.new_page()
    console = Console(page)
    page.goto(f"{server.url}/ui/cameras/dup-cam")
    (name, data) = boards.board_pngs()[0]
    copies: list[FilePayload] = [
        {"name": f"copy{i}-{name}", "mimeType": "image/png", "buffer": data} for i in range(3)
    ]
    page.set_input_files("#upload [name=images]", copies)
    page.fill("#upload [name=pattern]", "9x6")
    page.fill("#upload [name=square_size]", "1")
    page.select_option("#upload [name=model]", "piecewise")
    page.click("#upload button[type=submit]")
    page.wait_for_selector(
        "#job-status.rejected, #job-status.succeeded, #job-status.failed", timeout=JOB_TIMEOUT_MS
    )
    assert page.locator("#job-status").get_attribute("class") == "rejected"
    assert page.locator("#job-verdict-status").inner_text() == "fail"
    (listed,) = httpx.get(f"{server.url}/cameras/dup-cam/calibrations", timeout=60).json()
    job = httpx.get(f"{server.url}/calibrations/{listed['id']}", timeout=60).json()
    failures = [r for r in job["verdict"]["reasons"] if r["level"] == "fail"]
    assert failures, job["verdict"]
    shown = page.locator("#job-reasons li.verdict-fail").all_inner_texts()
    assert shown == [f"fail: {r['message']}" for r in failures]
    # the status line does not repeat the reasons the list shows
    status = page.locator("#job-status").inner_text()
    assert status.startswith("rejected by the quality gate: profile version 1")
    assert all(r["message"] not in status for r in failures)
    # the versions table was redrawn without a reload: the rejected version, activated only
    # when the operator confirms it
    row = page.locator("#version-1")
    row.wait_for(timeout=60_000)
    assert "rejected" in row.inner_text()
    assert row.locator("button[data-force=true]").inner_text() == "activate anyway"
    # stored for inspection, never served
    camera = httpx.get(f"{server.url}/cameras/dup-cam", timeout=60).json()
    assert camera["active_version"] is None, camera
    assert httpx.get(f"{server.url}/cameras/dup-cam/maps", timeout=60).status_code == 404
    # after a reload the job is still listed, with its state and error
    page.reload()
    assert "rejected" in page.locator(f"#job-{listed['id']}").inner_text()
    page.once("dialog", lambda dialog: dialog.dismiss())  # the operator declines
    page.click("#version-1 button[data-force=true]")
    assert httpx.get(f"{server.url}/cameras/dup-cam", timeout=60).json()["active_version"] is None
    assert console.errors == []


def test_activate_an_older_version(server: Server, browser: Browser) -> None:
    with httpx.Client(base_url=server.url, timeout=60) as client:
        client.post("/cameras", json={"id": "roll-back"})
        for n in range(2):
            r = client.put(
                "/cameras/roll-back/profile", content=boards.profile_variant(n).to_json()
            )
            assert r.status_code == 201, r.text
    page = browser.new_page()
    console = Console(page)
    page.goto(f"{server.url}/ui/cameras/roll-back")
    assert "active" in page.locator("#version-2").inner_text()
    with page.expect_navigation(wait_until="domcontentloaded"):
        page.click("#version-1 button[data-activate]")
    assert "active" in page.locator("#version-1").inner_text()
    assert page.locator("#version-2 button[data-activate]").count() == 1
    frame = page.frame_locator("iframe.report")
    frame.locator("#lines img").wait_for(timeout=120_000)
    assert console.errors == []


def test_login_cookie_and_csrf_in_the_browser(tmp_path: Path, browser: Browser) -> None:
    """With tokens set the pages send the browser to the login form; after logging in with
    a write token the page's own script creates a camera (the cookie and its CSRF header)
    and activates a version; a read token's login sees the pages but its change is 403."""
    env = {"UNDISTORT_READ_TOKENS": "r-token", "UNDISTORT_WRITE_TOKENS": "w-token"}
    srv = start_server(tmp_path, env)
    try:
        with httpx.Client(
            base_url=srv.url, timeout=60, headers={"Authorization": "Bearer w-token"}
        ) as c:
            c.post("/cameras", json={"id": "guarded"})
            for n in range(2):
                doc = boards.profile_variant(n).to_json()
                assert c.put("/cameras/guarded/profile", content=doc).status_code == 201
        page = browser.new_page()
        page.goto(f"{srv.url}/ui/cameras/guarded")
        assert "/login" in page.url
        page.fill("#login [name=token]", "w-token")
        with page.expect_navigation():
            page.click("#login button[type=submit]")
        assert page.url.endswith("/ui/cameras/guarded")
        cookies = {c["name"]: c for c in page.context.cookies()}
        assert (
            cookies["undistort_token"]["httpOnly"]
            and cookies["undistort_token"]["sameSite"] == "Strict"
        )
        assert page.evaluate("document.cookie").find("undistort_token") == -1  # not for scripts
        with page.expect_navigation():
            page.click("#version-1 button[data-activate]")
        assert "active" in page.locator("#version-1").inner_text()
        page.goto(srv.url + "/")
        page.fill("#new-camera [name=id]", "made-in-browser")
        with page.expect_navigation():
            page.click("#new-camera button[type=submit]")
        assert page.url.endswith("/ui/cameras/made-in-browser")
        # log out, log in with the read token: pages yes, changes no
        with page.expect_navigation():
            page.click("form.logout button")
        page.goto(srv.url + "/")
        assert "/login" in page.url
        page.fill("#login [name=token]", "r-token")
        with page.expect_navigation():
            page.click("#login button[type=submit]")
        page.fill("#new-camera [name=id]", "not-allowed")
        page.click("#new-camera button[type=submit]")
        page.wait_for_selector("#new-camera-status.error")
        assert "role" in page.locator("#new-camera-status").inner_text()
        page.close()
    finally:
        srv.stop()


@pytest.mark.parametrize("page, shown", [("/docs", ".swagger-ui .info .title"), ("/redoc", "h1")])
def test_the_api_docs_render_from_this_server_under_its_policy(
    server: Server, browser: Browser, page: str, shown: str
) -> None:
    """Swagger UI and ReDoc draw the API from the server's own files: no request leaves
    the server's origin, and no Content-Security-Policy violation (a console error)."""
    tab = browser.new_page()
    console = Console(tab)
    loaded: list[str] = []  # what the page got; a request the policy blocks fails instead
    tab.on("requestfinished", lambda r: loaded.append(r.url))
    tab.goto(server.url + page)
    tab.locator(shown).first.wait_for(timeout=60_000)
    assert "undistort" in tab.locator(shown).first.inner_text()
    tab.close()
    # ReDoc's side menu asks its vendor's CDN for a badge image: the policy refuses that
    # (the one thing the policy is for), which the console reports; nothing else may fail
    blocked_badge = "https://cdn.redoc.ly/redoc/logo-mini.svg' violates"
    assert [e for e in console.errors if blocked_badge not in e] == []
    ours = (server.url + "/", f"blob:{server.url}/")  # ReDoc's worker is a blob: of this origin
    assert loaded and all(u.startswith(ours) for u in loaded), loaded


def test_artifacts_folder_is_ignored() -> None:
    assert "test-artifacts/" in (ROOT / ".gitignore").read_text().split()
