"""FastAPI dependencies: the app's settings, store, caches and jobs.

Everything a route needs comes from ``request.app.state`` (built by
:func:`service.main.create_app`), never from a module-level singleton.
Authentication is not a dependency: :class:`service.middleware.Gate` does it
before the body is read.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Annotated, TypeVar
from urllib.parse import urlencode

from fastapi import Depends, Query, Request, Response

from service.jobs import JobRunner
from service.maps_service import MapsService
from service.metrics import Metrics
from service.settings import Settings
from service.store import Store

T = TypeVar("T")


def _app_state(name: str, kind: type[T]) -> Callable[[Request], Awaitable[T]]:
    """The dependency that reads ``request.app.state.<name>``, a ``kind``.

    A coroutine, so FastAPI runs it on the event loop instead of its thread pool.
    """

    async def get(request: Request) -> T:
        value: T = getattr(request.app.state, name)
        return value

    get.__name__ = get.__qualname__ = f"get_{name}"
    return get


get_settings = _app_state("settings", Settings)
get_store = _app_state("store", Store)
get_jobs = _app_state("jobs", JobRunner)
get_maps = _app_state("maps", MapsService)
get_metrics = _app_state("metrics", Metrics)


#: The largest page of a list, and its default.
MAX_PAGE, DEFAULT_PAGE = 1000, 100


@dataclass(frozen=True)
class Page:
    """``limit`` / ``offset`` of a list route."""

    limit: int
    offset: int
    request: Request

    def link_next(self, response: Response, count: int) -> None:
        """A ``Link: <...>; rel="next"`` header when this page is full (relative URL)."""
        if count < self.limit:
            return
        query = {**self.request.query_params, "offset": str(self.offset + count)}
        response.headers["Link"] = f'<{self.request.url.path}?{urlencode(query)}>; rel="next"'


def get_page(
    request: Request,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE, description="page size")] = DEFAULT_PAGE,
    offset: Annotated[int, Query(ge=0, le=2**31 - 1, description="items to skip")] = 0,
) -> Page:
    return Page(limit, offset, request)


StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
JobsDep = Annotated[JobRunner, Depends(get_jobs)]
MapsDep = Annotated[MapsService, Depends(get_maps)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
PageQuery = Annotated[Page, Depends(get_page)]
