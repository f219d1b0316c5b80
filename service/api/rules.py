"""What a route declares about itself beyond its method and path.

A rule is a dependency that does nothing: its presence on a route is the
declaration, read from the routes when the app is built (the Gate's roles, the
body limits), so no path is written a second time outside its route.
"""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import Depends, params
from starlette.routing import BaseRoute


@dataclass(frozen=True)
class RouteRule:
    async def __call__(self) -> None:
        return None


@dataclass(frozen=True)
class Open(RouteRule):
    """Never behind a token: probes, scrapers, the login form."""


@dataclass(frozen=True)
class WebPage(RouteRule):
    """An HTML page: a browser without credentials is sent to the login form."""


@dataclass(frozen=True)
class ReadOnly(RouteRule):
    """A POST that computes from stored data and changes nothing: the read role suffices."""


@dataclass(frozen=True)
class BodyLimit(RouteRule):
    """The route's body may be as large as the setting ``setting`` says (bytes)."""

    setting: str


#: The dependency that marks a route open to all.
OPEN = Depends(Open())
#: The dependency that marks an HTML page.
WEB_PAGE = Depends(WebPage())
#: The dependency that marks a read-only POST.
READS_ONLY = Depends(ReadOnly())


def body_limit(setting: str) -> params.Depends:
    """The dependency that gives a route the body limit of the setting ``setting``."""
    return Depends(BodyLimit(setting))


def rules_of(route: BaseRoute) -> list[RouteRule]:
    """The rules ``route`` declares (none for a route that is not FastAPI's)."""
    dependant = getattr(route, "dependant", None)
    if dependant is None:
        return []
    return [d.call for d in dependant.dependencies if isinstance(d.call, RouteRule)]


def paths_with(routes: list[BaseRoute], rule: type[RouteRule]) -> frozenset[str]:
    """The templates of the routes that declare a ``rule``."""
    return frozenset(
        str(getattr(r, "path", "")) for r in routes if any(isinstance(x, rule) for x in rules_of(r))
    )
