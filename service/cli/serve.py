"""``undistort serve``: run the HTTP service with uvicorn.

Configuration comes from ``UNDISTORT_*`` environment variables (see
:class:`service.settings.Settings`); by default SQLite in ``./data``.
"""

from __future__ import annotations

import argparse
from typing import Any

from service.cli.common import add_command


def register(subparsers: Any) -> None:
    p = add_command(subparsers, "serve", run)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--workers", type=int, default=1, help="HTTP worker processes (default 1)")
    p.add_argument(
        "--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"]
    )


def run(args: argparse.Namespace) -> int:
    """Run the REST service.

    Run the REST service (configuration: UNDISTORT_* environment variables)."""
    import uvicorn

    from service.settings import Settings
    from service.startup import StartupError, preflight

    if args.workers < 1:
        raise SystemExit("undistort serve: --workers must be >= 1")
    settings = Settings()
    try:  # here, before uvicorn: its start-up failures are a traceback per worker
        preflight(settings)
    except StartupError as exc:
        raise SystemExit(f"undistort serve: {exc}") from None
    _raise_file_limit(settings.max_connections + 256)
    uvicorn.run(
        "service.main:app_from_env",
        factory=True,
        host=args.host,
        port=args.port,
        workers=args.workers,
        log_level=args.log_level,
        proxy_headers=False,
        server_header=False,
        # slow clients: service/connections.py bounds the request head's time and size and
        # the open connections (its 503 is the JSON error body, at accept time, which
        # uvicorn's limit_concurrency is not); uvicorn closes idle keep-alive connections
        http="service.connections:GuardedHttpToolsProtocol",
        timeout_keep_alive=settings.keep_alive_seconds,
        h11_max_incomplete_event_size=settings.max_header_bytes,
    )
    return 0


def _raise_file_limit(wanted: int) -> None:
    """Let the process hold ``wanted`` file descriptors if the hard limit allows."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and soft < wanted:
        target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
