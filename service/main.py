"""The FastAPI application: :func:`create_app` builds it from :class:`Settings`.

Start-up (the lifespan) opens the store, applies the migrations, marks jobs
cut off by a previous stop as interrupted and starts the job runner; nothing
happens at import time, so tests build apps on temporary databases.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi

from service.api import calibrations, cameras, health, images, maps, points, profiles, report
from service.deps import require_token
from service.errors import install_error_handlers
from service.jobs import SUPERVISOR_ENV, JobRunner, exit_with_parent, set_decoder_limit
from service.maps_service import MapsService
from service.metrics import Metrics
from service.middleware import BodyLimit, RecordMetrics
from service.migrations import upgrade
from service.schemas import ErrorBody
from service.settings import Settings
from service.store import Store
from service.web import pages

log = logging.getLogger(__name__)

API_VERSION = "1.0.0"
DESCRIPTION = """\
Camera profiles with versioned calibrations, calibration jobs, `cv2.remap`
tables, corrected images and points. Errors are `{"error": code, "detail": text}`.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    """The application for ``settings`` (default: from the environment)."""
    settings = settings or Settings()
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        set_decoder_limit(settings.max_image_pixels)
        store = Store(settings.url)
        upgrade(store.engine)
        jobs = JobRunner(store, settings)
        jobs.on_finish = lambda cid, status: metrics.jobs.labels(status).inc()
        maps_service = MapsService(store, settings.map_cache_bytes, settings.max_map_pixels)
        metrics.jobs_running.set_function(jobs.pending)
        jobs.start()
        app.state.store, app.state.jobs, app.state.maps = store, jobs, maps_service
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
    )
    app.state.settings = settings
    app.state.metrics = metrics
    metrics.watch_cache(
        lambda: app.state.maps.stats() if hasattr(app.state, "maps") else (0, 0, 0, 0)
    )
    install_error_handlers(app)
    guarded = [Depends(require_token)]
    for module in (cameras, profiles, calibrations, maps, images, points, report, pages):
        app.include_router(module.router, dependencies=guarded)
    app.include_router(health.router)
    if settings.cors_origin_list:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origin_list,
            allow_methods=["*"],
            allow_headers=["*"],
            expose_headers=["ETag", "X-Profile-Version"],
        )
    app.add_middleware(BodyLimit, limit=settings.max_upload_bytes)
    app.add_middleware(RecordMetrics, metrics=metrics)
    install_openapi(app)
    return app


#: Errors any operation can answer: (status, when). 422 replaces FastAPI's own body.
_COMMON_ERRORS = {
    "401": "a bearer token is needed (UNDISTORT_API_TOKENS / UNDISTORT_READ_TOKENS set)",
    "403": "the bearer token is not allowed",
    "422": "invalid input",
    "503": "the database is unavailable",
}
_BODY_ERRORS = {"400": "the body cannot be parsed", "413": "the body is over the upload limit"}


def install_openapi(app: FastAPI) -> None:
    """Document the one error body on every operation (what the handlers really send)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        doc = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes
        )
        ref = {"$ref": "#/components/schemas/ErrorBody"}
        error = {"application/json": {"schema": ref}}
        for methods in doc.get("paths", {}).values():
            for op in methods.values():
                responses = op.setdefault("responses", {})
                extra = dict(_COMMON_ERRORS)
                if "requestBody" in op:
                    extra.update(_BODY_ERRORS)
                for status, text in extra.items():
                    entry = responses.setdefault(status, {"description": text})
                    entry["content"] = error
        schemas = doc.setdefault("components", {}).setdefault("schemas", {})
        schemas.pop("HTTPValidationError", None)
        schemas.pop("ValidationError", None)
        schemas["ErrorBody"] = ErrorBody.model_json_schema()
        app.openapi_schema = doc
        return doc

    app.openapi = openapi  # type: ignore[method-assign]


def app_from_env() -> FastAPI:
    """The uvicorn factory (``uvicorn --factory service.main:app_from_env``)."""
    if multiprocessing.parent_process() is not None:
        # a worker of `undistort serve --workers N`: a SIGKILLed supervisor cannot stop
        # it, so it ends itself rather than live on holding the port and its jobs
        threading.Thread(target=exit_with_parent, args=(os.getppid(),), daemon=True).start()
        os.environ[SUPERVISOR_ENV] = str(os.getppid())  # inherited by its job workers
    return create_app(Settings())
