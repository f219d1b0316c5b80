"""The web login: ``GET/POST /login`` and ``POST /logout``.

The cookies it sets and how a request's credentials are read are
:mod:`service.credentials`.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlencode

from fastapi import APIRouter, Form, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse

from service.api.rules import OPEN
from service.auth import Tokens
from service.credentials import clear_login_cookies, set_login_cookies
from service.deps import SettingsDep
from service.web import render

router = APIRouter(include_in_schema=False, dependencies=[OPEN])


def _safe_next(target: str) -> str:
    """A path on this site (never ``//host`` or ``https://host``: no open redirect)."""
    if not target.startswith("/") or target.startswith("//") or "\\" in target:
        return "/"
    return target


def _same_origin(request: Request) -> bool:
    """A form post from a page of this site (browsers send Origin with every POST)."""
    origin = request.headers.get("origin")
    if origin is None or origin == "null":
        return origin is None  # no Origin: not a browser's cross-site form
    host = request.headers.get("host", "")
    return origin.split("://", 1)[-1] == host


@router.get("/login", response_class=HTMLResponse)
def login_page(
    next: Annotated[str, Query(max_length=2000)] = "/",
    error: Annotated[str | None, Query(max_length=20)] = None,
) -> HTMLResponse:
    return render.page(
        "login.html", "undistort: log in", script=False, next=_safe_next(next), error=bool(error)
    )


@router.post("/login")
def login(
    request: Request,
    settings: SettingsDep,
    token: Annotated[str, Form(max_length=4096)],
    next: Annotated[str, Form(max_length=2000)] = "/",
) -> RedirectResponse:
    """Check the token and keep it in the login cookie; back to the page asked for."""
    target = _safe_next(next)
    if not _same_origin(request) or Tokens.from_settings(settings).role_of(token) is None:
        return RedirectResponse(
            "/login?" + urlencode({"next": target, "error": "1"}), status_code=303
        )
    response = RedirectResponse(target, status_code=303)
    set_login_cookies(response, token, secure=request.url.scheme == "https")
    return response


@router.post("/logout")
def logout(request: Request) -> RedirectResponse:
    response = RedirectResponse("/login", status_code=303)
    if _same_origin(request):
        clear_login_cookies(response)
    return response
