"""FastAPI dependencies: the app's settings, store, caches and jobs, and auth.

Everything a route needs comes from ``request.app.state`` (built by
:func:`service.main.create_app`), never from a module-level singleton.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.errors import ForbiddenError, UnauthorizedError
from service.jobs import JobRunner
from service.maps_service import MapsService
from service.metrics import Metrics
from service.settings import Settings
from service.store import Store

WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_store(request: Request) -> Store:
    store: Store = request.app.state.store
    return store


def get_jobs(request: Request) -> JobRunner:
    jobs: JobRunner = request.app.state.jobs
    return jobs


def get_maps(request: Request) -> MapsService:
    maps: MapsService = request.app.state.maps
    return maps


def get_metrics(request: Request) -> Metrics:
    metrics: Metrics = request.app.state.metrics
    return metrics


_bearer = HTTPBearer(auto_error=False, description="UNDISTORT_API_TOKENS / UNDISTORT_READ_TOKENS")


def token_matches(given: str, tokens: tuple[str, ...]) -> bool:
    """Constant-time check of ``given`` against every token (no early exit)."""
    given_b = given.encode()
    found = False
    for token in tokens:
        found |= hmac.compare_digest(given_b, token.encode())
    return found


def require_token(
    request: Request,
    settings: Annotated[Settings, Depends(get_settings)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Writes need a token of ``UNDISTORT_API_TOKENS`` when it is set; reads one of
    ``UNDISTORT_READ_TOKENS`` (or a write token) when that is set."""
    writes = settings.write_token_set
    if request.method in WRITE_METHODS:
        tokens = writes
    else:
        reads = settings.read_token_set
        tokens = reads + writes if reads else ()
    if not tokens:
        return
    if credentials is None or not credentials.credentials:
        raise UnauthorizedError(
            "this request needs 'Authorization: Bearer <token>'", {"WWW-Authenticate": "Bearer"}
        )
    if not token_matches(credentials.credentials, tokens):
        raise ForbiddenError("the bearer token is not allowed to do this")


StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
JobsDep = Annotated[JobRunner, Depends(get_jobs)]
MapsDep = Annotated[MapsService, Depends(get_maps)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
