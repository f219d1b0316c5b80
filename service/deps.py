"""FastAPI dependencies: the app's settings, store, caches and jobs.

Everything a route needs comes from ``request.app.state`` (built by
:func:`service.main.create_app`), never from a module-level singleton.
Authentication is not a dependency: :class:`service.middleware.Gate` does it
before the body is read.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from service.jobs import JobRunner
from service.maps_service import MapsService
from service.metrics import Metrics
from service.settings import Settings
from service.store import Store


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


StoreDep = Annotated[Store, Depends(get_store)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
JobsDep = Annotated[JobRunner, Depends(get_jobs)]
MapsDep = Annotated[MapsService, Depends(get_maps)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
