"""Conditional GETs: one ETag rule for every cached representation (maps, reports, profiles).

``If-None-Match`` is matched as RFC 9110 says for a GET: the weak comparison
(a ``W/`` prefix is ignored) against each listed tag, and ``*`` matches any.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Header, Response

#: The ``If-None-Match`` request header of a route that answers 304.
IfNoneMatch = Annotated[str | None, Header()]
#: The 304 of a route's documented responses.
NOT_MODIFIED: dict[int | str, dict[str, Any]] = {
    304: {"description": "not modified (If-None-Match matched the ETag)"}
}


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """Whether ``If-None-Match`` names ``etag`` (weakly) or is ``*``."""
    if if_none_match is None:
        return False
    tags = [t.strip().removeprefix("W/") for t in if_none_match.split(",")]
    return "*" in tags or etag.removeprefix("W/") in tags


def not_modified(if_none_match: str | None, headers: dict[str, str]) -> Response | None:
    """The 304 answer (with the representation's ``headers``, its ETag among them) when
    ``If-None-Match`` matches; None when the body must be sent."""
    if etag_matches(if_none_match, headers["ETag"]):
        return Response(status_code=304, headers=headers)
    return None
