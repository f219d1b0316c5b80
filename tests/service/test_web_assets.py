"""What the browser is told and given: the security headers on every answer, the API
documentation served from this server's own static files (no other origin), and a
stale login cookie on a page sent to the login form.

In-process (TestClient): headers and routes only; tests/e2e/test_browser.py renders
/docs and /redoc in Chromium under the policy.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.credentials import TOKEN_COOKIE
from service.main import create_app
from service.settings import Settings

TOKENS = {"read_tokens": "r", "write_tokens": "w", "admin_tokens": "a"}


@pytest.fixture(scope="module")
def http(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("assets"), **TOKENS)
    with TestClient(create_app(settings)) as c:
        yield c


def _directives(policy: str) -> dict[str, list[str]]:
    parts = (d.split() for d in policy.split(";") if d.strip())
    return {p[0]: p[1:] for p in parts}


@pytest.mark.parametrize(
    "path, auth, status",
    [
        ("/", "r", 200),
        ("/login", None, 200),
        ("/docs", "r", 200),
        ("/redoc", "r", 200),
        ("/cameras", "r", 200),
        ("/cameras", None, 401),  # the refusal carries them too
        ("/no-such-route", "r", 404),
        ("/static/ui/style.css", None, 200),
    ],
)
def test_every_answer_forbids_framing_sniffing_and_other_origins(
    http: TestClient, path: str, auth: str | None, status: int
) -> None:
    headers = {"Authorization": f"Bearer {auth}"} if auth else {}
    r = http.get(path, headers=headers, follow_redirects=False)
    assert r.status_code == status, r.text
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["x-content-type-options"] == "nosniff"
    policy = _directives(r.headers["content-security-policy"])
    assert policy["frame-ancestors"] == ["'none'"]
    assert policy["default-src"] == ["'none'"]
    assert policy["script-src"] == ["'self'"]  # no inline script, no other origin
    sources = {s for values in policy.values() for s in values}
    assert not [s for s in sources if "." in s or "//" in s or s in ("*", "https:", "http:")]


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_docs_load_everything_from_this_server(http: TestClient, page: str) -> None:
    html = http.get(page, headers={"Authorization": "Bearer r"}).text
    assert "<script>" not in html and "cdn" not in html.lower()
    urls = re.findall(r'(?:src|href|spec-url)="([^"]+)"', html)
    assert urls and all(u.startswith("/") and not u.startswith("//") for u in urls), urls
    for url in urls:  # the static files are open, without a token: they are public code
        r = http.get(
            url, headers={} if url.startswith("/static/") else {"Authorization": "Bearer r"}
        )
        assert r.status_code == 200, url
        assert r.headers["x-content-type-options"] == "nosniff"
    assert "/static/docs/swagger-ui-bundle.js" in urls or page == "/redoc"
    js = http.get("/static/docs/swagger-ui-bundle.js").text
    assert len(js) > 500_000 and "SwaggerUIBundle" in js  # the real bundle, as pinned


def test_the_pages_load_their_style_and_script_as_files(http: TestClient) -> None:
    html = http.get("/", headers={"Authorization": "Bearer r"}).text
    assert "<script>" not in html and "<style>" not in html
    assert 'src="/static/ui/pages.js"' in html and 'href="/static/ui/style.css"' in html
    own = Path(__file__).resolve().parents[2] / "service" / "web" / "static" / "pages.js"
    assert http.get("/static/ui/pages.js").text == own.read_text()


@pytest.mark.parametrize("page", ["/", "/ui/cameras/x", "/docs"])
def test_a_stale_login_cookie_on_a_page_lands_on_the_login_form(
    http: TestClient, page: str
) -> None:
    http.cookies.set(TOKEN_COOKIE, "revoked-token")
    try:
        r = http.get(page, follow_redirects=False)
        api = http.get("/cameras", follow_redirects=False)
    finally:
        http.cookies.clear()
    assert r.status_code == 303 and r.headers["location"].startswith("/login?next=")
    assert f'{TOKEN_COOKIE}=""' in r.headers["set-cookie"]  # and the stale cookie is dropped
    assert api.status_code == 403 and api.json()["error"] == "forbidden"  # an API call: JSON
