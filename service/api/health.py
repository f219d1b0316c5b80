"""``/healthz``, ``/readyz`` and ``/metrics`` (open, without tokens, for probes and scrapers)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from service.api.rules import OPEN
from service.deps import MetricsDep, StoreDep
from service.errors import UnavailableError
from service.schemas import ErrorBody, Health, Ready

router = APIRouter(tags=["health"], dependencies=[OPEN])


@router.get("/healthz")
def healthz() -> Health:
    """The process is up."""
    return Health(status="ok")


@router.get("/readyz", responses={503: {"model": ErrorBody}})
def readyz(store: StoreDep, request: Request) -> Ready:
    """The database answers; ``warnings`` names insecure configuration."""
    try:
        store.ping()
    except Exception as exc:
        raise UnavailableError(f"database not reachable: {type(exc).__name__}") from exc
    return Ready(status="ready", warnings=request.app.state.tokens.warnings())


@router.get(
    "/metrics",
    response_class=Response,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}},
)
def metrics(m: MetricsDep) -> Response:
    """Prometheus text format."""
    return Response(m.render(), media_type="text/plain; version=0.0.4; charset=utf-8")
