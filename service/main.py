"""The FastAPI application: :func:`create_app` builds it from :class:`Settings`.

Start-up (the lifespan) opens the store, applies the migrations, marks jobs
cut off by a previous stop as interrupted and starts the job runner; nothing
happens at import time, so tests build apps on temporary databases.
"""

from __future__ import annotations

import functools
import logging
import multiprocessing
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, params
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute

from calib.maps import TABLE_POOL
from service.api import (
    calibrations,
    cameras,
    checks,
    health,
    images,
    maps,
    planes,
    points,
    profiles,
    report,
)
from service.api.rules import BodyLimit, Open, ReadOnly, paths_with, rules_of
from service.auth import Role, Tokens, required_role
from service.budget import ByteBudget
from service.handlers import install_error_handlers
from service.jobs import JobRunner
from service.maps_service import MapsService
from service.metrics import Metrics
from service.middleware import BodyRules, Gate, HttpSemantics, RecordMetrics
from service.records import REJECTED, SUCCEEDED, VERIFICATION
from service.routing import flat_routes
from service.schemas import DistortPointsRequest, ErrorBody, PlanePointsRequest, PointsRequest
from service.settings import Settings
from service.startup import open_store
from service.store import Store
from service.web import login, pages
from service.web.assets import SecurityHeaders, install_docs
from service.worker import SUPERVISOR_ENV, die_with_parent, set_decoder_limit

log = logging.getLogger(__name__)

API_VERSION = "1.0.0"
DESCRIPTION = """\
Camera profiles with versioned calibrations, calibration jobs, `cv2.remap`
tables, corrected images and points. Errors are `{"error": code, "detail": text}`.
"""


def _count_job(store: Store, metrics: Metrics, cid: str, status: str) -> None:
    """Count a finished job by outcome and, when it has one, by its verdict: the quality
    gate's of a calibration's fit, pass/fail of a verification (as a synchronous one)."""
    metrics.jobs.labels(status).inc()
    if status not in (SUCCEEDED, REJECTED):
        return
    try:
        job = store.get_job(cid, kind=None)
    except Exception as exc:  # the count is best effort; the job is recorded anyway
        log.warning("job %s: verdict not counted: %s", cid, type(exc).__name__)
        return
    verdict = (job.result or {}).get("verdict") or {}
    if job.kind == VERIFICATION:
        metrics.verifications.labels(str(verdict)).inc()
    else:
        metrics.verdicts.labels(str(verdict.get("status", "unknown"))).inc()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The application for ``settings`` (default: from the environment)."""
    settings = settings or Settings()
    metrics = Metrics()
    tokens = Tokens.from_settings(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        set_decoder_limit(settings.max_image_pixels)
        TABLE_POOL.limit = settings.table_pool_bytes
        store = open_store(settings)
        jobs = JobRunner(store, settings)
        jobs.on_event = functools.partial(_count_job, store, metrics)
        budget = ByteBudget(
            settings.map_build_bytes, settings.map_build_queue, settings.map_build_wait_seconds
        )
        maps_service = MapsService(store, settings.map_cache_bytes, settings.max_map_pixels, budget)
        metrics.jobs_running.set_function(jobs.pending)
        metrics.watch_queue(store.queued)
        jobs.start()
        app.state.store, app.state.jobs, app.state.maps = store, jobs, maps_service
        for warning in tokens.warnings():
            log.warning("INSECURE CONFIGURATION: %s", warning)
        log.info(
            "undistort service ready on %s", store.engine.url.render_as_string(hide_password=True)
        )
        try:
            yield
        finally:
            jobs.stop()
            store.close()

    app = FastAPI(
        title="undistort",
        version=API_VERSION,
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # FastAPI's pages load their scripts from a CDN: ours are served here
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.metrics = metrics
    app.state.tokens = tokens
    app.state.reports = report.new_report_cache()
    metrics.watch_cache(
        lambda: app.state.maps.stats() if hasattr(app.state, "maps") else (0, 0, 0, 0)
    )
    install_error_handlers(app)
    # every route is guarded by the Gate middleware (service/auth.py's role table)
    for module in (
        cameras,
        profiles,
        calibrations,
        checks,
        maps,
        images,
        points,
        planes,
        report,
        pages,
        login,
    ):
        app.include_router(module.router)
    app.include_router(health.router)
    install_docs(app)
    app.router.redirect_slashes = False  # HttpSemantics redirects, without the Host header
    app.add_middleware(
        Gate,
        router=app.router,
        tokens=tokens,
        guard_docs=settings.guard_docs,
        body=body_rules(app, settings),
    )
    app.add_middleware(HttpSemantics, router=app.router)
    if settings.cors_origin_list:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origin_list,
            allow_methods=["*"],
            allow_headers=["*"],
            expose_headers=["ETag", "X-Profile-Version", "X-Camera-Matrix", "X-ROI"],
        )
    app.add_middleware(RecordMetrics, metrics=metrics)
    app.add_middleware(SecurityHeaders)
    install_openapi(app, settings.guard_docs)
    return app


def body_rules(app: FastAPI, settings: Settings) -> BodyRules:
    """The body limit of each route: uploads get the upload limit, the rest far less."""
    limits: dict[tuple[str, str], int] = {}
    for route in flat_routes(app.router):
        if not isinstance(route, APIRoute):
            continue
        declared = [r.setting for r in rules_of(route) if isinstance(r, BodyLimit)]
        if any(isinstance(f.field_info, params.File) for f in route.dependant.body_params):
            declared.append("max_upload_bytes")
        for setting in declared[:1]:
            for method in route.methods or ():
                limits[(method, route.path)] = int(getattr(settings, setting))
    return BodyRules(
        limits=limits,
        default=settings.max_json_bytes,
        idle_seconds=settings.body_idle_seconds,
        total_seconds=settings.body_total_seconds,
    )


#: Errors any operation can answer: (status, when). 422 replaces FastAPI's own body.
_COMMON_ERRORS = {
    "401": "a bearer token is needed (the route's role has tokens set)",
    "403": "the bearer token does not hold the route's role",
    "405": "the method is not allowed here (the Allow header lists those that are)",
    "422": "invalid input",
    "500": "an unexpected error (the server log has the details)",
    "503": "the database is unavailable",
}
_BODY_ERRORS = {
    "400": "the body cannot be parsed",
    "408": "the body did not arrive in time",
    "413": "the body is over the route's limit",
}


def install_openapi(app: FastAPI, guard_docs: bool = True) -> None:
    """Document the one error body and the role each operation needs (as the Gate applies it)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        doc = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes
        )
        routes = flat_routes(app.router)
        reads, open_paths = paths_with(routes, ReadOnly), paths_with(routes, Open)
        ref = {"$ref": "#/components/schemas/ErrorBody"}
        error = {"application/json": {"schema": ref}}
        for path, methods in doc.get("paths", {}).items():
            for method, op in methods.items():
                role = required_role(method.upper(), path, guard_docs, reads, open_paths)
                op["x-required-role"] = "none" if role is None else role.name.lower()
                if role is not None:
                    op["security"] = [{"bearer": []}]
                responses = op.setdefault("responses", {})
                extra = dict(_COMMON_ERRORS)
                if "requestBody" in op:
                    extra.update(_BODY_ERRORS)
                for status, text in extra.items():
                    entry = responses.setdefault(status, {"description": text})
                    entry["content"] = error
        components = doc.setdefault("components", {})
        components["securitySchemes"] = {
            "bearer": {
                "type": "http",
                "scheme": "bearer",
                "description": "a token of UNDISTORT_READ_TOKENS, UNDISTORT_WRITE_TOKENS "
                "(UNDISTORT_API_TOKENS) or UNDISTORT_ADMIN_TOKENS; a role's routes are open "
                f"while it has no tokens. Roles: {', '.join(r.name.lower() for r in Role)}.",
            }
        }
        schemas = components.setdefault("schemas", {})
        schemas.pop("HTTPValidationError", None)
        schemas.pop("ValidationError", None)
        schemas["ErrorBody"] = ErrorBody.model_json_schema()
        for body in (
            PointsRequest,
            DistortPointsRequest,
            PlanePointsRequest,
        ):  # parsed in a thread, not by FastAPI
            schemas[body.__name__] = body.model_json_schema()
        app.openapi_schema = doc
        return doc

    app.openapi = openapi  # type: ignore[method-assign]


def app_from_env() -> FastAPI:
    """The uvicorn factory (``uvicorn --factory service.main:app_from_env``)."""
    if multiprocessing.parent_process() is not None:
        # a worker of `undistort serve --workers N`: a SIGKILLed supervisor cannot stop
        # it, so it ends with it rather than live on holding the port and its jobs
        # (uvicorn starts its workers from the supervisor's main thread)
        supervisor = multiprocessing.parent_process().pid  # type: ignore[union-attr]
        os.environ[SUPERVISOR_ENV] = str(supervisor)  # inherited by its job workers
        die_with_parent(int(supervisor or 0))
    return create_app(Settings())
