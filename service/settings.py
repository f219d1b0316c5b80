"""Service configuration, read from ``UNDISTORT_*`` environment variables.

The app receives a :class:`Settings` through :func:`service.main.create_app`;
nothing reads the environment at import time, so tests build apps on
temporary databases with their own settings.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from calib.calibration import QualityPolicy


def _positive(default: float, description: str) -> Any:
    """A setting that must be greater than 0 (pydantic's ``Field(gt=0)``)."""
    return Field(default=default, gt=0, description=description)


def _split_tokens(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


class Settings(BaseSettings):
    """Every knob of the service; ``UNDISTORT_<NAME>`` sets ``<name>``."""

    model_config = SettingsConfigDict(env_prefix="UNDISTORT_", extra="ignore")

    data_dir: Path = Field(
        default=Path("data"),
        description="Where the embedded SQLite database lives (the container image sets /data, "
        "its volume).",
    )
    database_url: str | None = Field(
        default=None,
        description="SQLAlchemy URL, e.g. postgresql+psycopg://user:password@host:5432/db to share "
        "one database between replicas; unset: SQLite in data_dir.",
    )
    read_tokens: str = Field(
        default="",
        description="Comma-separated bearer tokens of the read role (maps, profiles, reports, "
        "points, corrected images); unset: reads are open.",
    )
    write_tokens: str = Field(
        default="",
        description="Comma-separated bearer tokens of the write role (create, calibrate, import, "
        "activate); they can read too.",
    )
    api_tokens: str = Field(
        default="",
        description="The former name of write_tokens (both lists are write tokens).",
    )
    admin_tokens: str = Field(
        default="",
        description="Comma-separated bearer tokens of the admin role (delete); they can do "
        "everything. Unset: write tokens are admins too (as before roles existed).",
    )
    guard_docs: bool = Field(
        default=True,
        description="/docs, /redoc and /openapi.json need a read token when reads do.",
    )

    max_upload_bytes: int = _positive(
        256 * 2**20, "Largest upload (images, points files; then 413)."
    )
    max_json_bytes: int = _positive(64 * 2**10, "Largest JSON body of the other routes (then 413).")
    max_points_bytes: int = _positive(
        8 * 2**20, "Largest body of /undistort-points, /distort-points (413)."
    )
    max_points_file_bytes: int = _positive(
        64 * 2**20,
        "Largest points file of a calibration or verification, checked before it is parsed "
        "(then 413).",
    )
    max_document_bytes: int = _positive(
        2**20, "Largest profile document to PUT /profile (then 413)."
    )
    header_timeout_seconds: float = _positive(
        10.0, "Longest time a request line and headers may take (then 408 and close)."
    )
    max_header_bytes: int = _positive(64 * 2**10, "Largest request line and headers (then 431).")
    keep_alive_seconds: int = _positive(5, "How long an idle keep-alive connection stays open.")
    max_connections: int = _positive(1000, "Most open connections per server process (then 503).")
    max_connections_per_client: int = _positive(
        200, "Most open connections of one client address (then 503)."
    )
    body_idle_seconds: float = _positive(
        30.0, "Longest pause between two pieces of a request body (then 408)."
    )
    body_total_seconds: float = _positive(
        600.0, "Longest time a request body may take in all (then 408)."
    )
    max_image_pixels: int = _positive(50_000_000, "Largest decoded image (w*h; then 413).")
    max_images: int = _positive(200, "Most images per calibration (then 413).")
    verify_max_images: int = _positive(
        50,
        "Most images (or points-file views) of one verification (then 413); "
        "past verify_sync_max_images it is queued as a job.",
    )
    verify_sync_max_images: int = _positive(
        5,
        "Most images (or views) of a verification answered at once (201); a "
        "larger one is queued as a job (202, poll its Location).",
    )
    verify_sync_max_pixels: int = _positive(
        40_000_000,
        "Most decoded pixels (sum of w*h) of a verification answered at once; "
        "more are queued as a job (bounded by max_job_pixels).",
    )
    verify_max_rms_px: float | None = Field(
        default=None,
        gt=0,
        allow_inf_nan=False,
        description="A fixed default threshold of a verification (pass when its RMS is at most "
        "this, px); unset: the model rule (compare with what the profile's calibration predicts).",
    )
    max_map_pixels: int = _positive(
        32 * 2**20,
        "Largest map (width*height): 33.5 MP, room for the 20-30 MP cameras of a "
        "line (8192x4096, 6576x4384); 8192x8192 needs a higher limit (then 422).",
    )
    map_build_bytes: int = _positive(
        2**30,
        "Memory budget of the map builds running at once (about 24 bytes a "
        "pixel each); builds past it wait.",
    )
    map_build_queue: int = Field(
        default=8, ge=0, description="Most map builds waiting for the budget (then 503)."
    )
    map_build_wait_seconds: float = Field(
        default=30.0, ge=0, description="Longest wait of a map build for the budget (then 503)."
    )
    map_cache_bytes: int = Field(
        default=512 * 2**20,
        ge=0,
        description="Byte limit of the in-memory maps cache (per server process).",
    )
    table_pool_bytes: int = Field(
        default=64 * 2**20,
        ge=0,
        description="Most bytes of table buffers kept for reuse by new map builds (calib.maps.pool: "
        "memory already touched, no page faults); at most this stays allocated beyond the "
        "cache. 0 turns the pool off.",
    )

    quality_thresholds: dict[str, float] = Field(
        default_factory=dict,
        description="Overrides of the quality gate's thresholds (calib.calibration.gate.QualityPolicy), "
        'as JSON, e.g. {"fail_rms_px": 3.0}; a job whose fit fails them ends rejected.',
    )
    calibration_max_evaluations: int = Field(
        default=200,
        gt=0,
        le=10_000,
        description="Cap on residual evaluations of each refinement (a fit that needs more "
        "did not converge, and the quality gate fails it).",
    )

    @field_validator("quality_thresholds")
    @classmethod
    def _known_thresholds(cls, value: dict[str, float]) -> dict[str, float]:
        QualityPolicy().with_overrides(value)  # names and values checked once, at start-up
        return value

    max_job_pixels: int = _positive(
        2_000_000_000, "Most decoded pixels (sum of w*h) over the images of one job (then 413)."
    )
    max_points: int = _positive(2_000_000, "Most image points in one points-file job (then 413).")

    job_workers: int = _positive(
        max(1, min(2, os.cpu_count() or 1)),
        "Job worker processes (calibrations, queued verifications) of each server "
        "process (jobs run at once).",
    )
    heartbeat_seconds: float = _positive(
        5.0, "How often a server says it is alive and renews the leases of its jobs."
    )
    instance_name: str = Field(
        default="",
        max_length=255,
        description="The name this server registers under (default: the host name). A "
        "server takes over the jobs of a dead server of its own name at once (its pid is "
        "gone), those of others when their lease expires.",
    )
    job_lease_seconds: float = _positive(
        30.0,
        "A running job's lease: a job whose server did not renew it for this long "
        "(the server died) is taken over by another server. At least 2 heartbeats.",
    )
    job_max_attempts: int = _positive(
        3,
        "Most starts of one job (counted afresh from a manual retry); a job "
        "whose server died this often fails (gave up after N attempts).",
    )
    job_timeout_seconds: float = _positive(
        900.0,
        "Longest one attempt of a job may run; then its worker is stopped and the "
        "job fails (timed out).",
    )
    job_poll_seconds: float = _positive(
        1.0, "How often a server looks for queued jobs and for cancelled or deleted ones it runs."
    )
    max_queued_jobs: int = _positive(
        32, "Most queued jobs (all servers); more submissions answer 503 with Retry-After."
    )
    max_jobs_per_camera: int = _positive(
        4, "Most queued or running jobs of one camera; more answer 429 with Retry-After."
    )
    job_retry_after_seconds: int = _positive(
        30, "The Retry-After of a submission refused for a full queue (503) or a busy camera (429)."
    )
    cors_origins: str = Field(
        default="", description="Comma-separated allowed browser origins (CORS); none by default."
    )

    @model_validator(mode="after")
    def _lease_outlasts_heartbeats(self) -> Settings:
        if self.job_lease_seconds < 2 * self.heartbeat_seconds:
            raise ValueError(
                f"job_lease_seconds ({self.job_lease_seconds}) must be at least twice "
                f"heartbeat_seconds ({self.heartbeat_seconds}): a lease is renewed every heartbeat"
            )
        return self

    @property
    def url(self) -> str:
        """The database URL actually used (SQLite in ``data_dir`` unless one is set)."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'undistort.sqlite3').resolve()}"

    @property
    def write_token_set(self) -> tuple[str, ...]:
        return _split_tokens(self.write_tokens) + _split_tokens(self.api_tokens)

    @property
    def admin_token_set(self) -> tuple[str, ...]:
        return _split_tokens(self.admin_tokens)

    @property
    def read_token_set(self) -> tuple[str, ...]:
        return _split_tokens(self.read_tokens)

    @property
    def cors_origin_list(self) -> list[str]:
        return list(_split_tokens(self.cors_origins))
