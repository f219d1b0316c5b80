"""Prometheus metrics of one app (own registry, so several apps can live in one process).

With ``--workers N`` each worker process reports its own figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from calib.maps import TABLE_POOL


class _CacheCollector(Collector):
    def __init__(self, stats: Callable[[], tuple[int, int, int, int]]) -> None:
        self._stats = stats

    def collect(self):  # type: ignore[no-untyped-def]
        hits, misses, size, entries = self._stats()
        yield CounterMetricFamily("undistort_maps_cache_hits", "maps served from the cache", hits)
        yield CounterMetricFamily("undistort_maps_cache_misses", "maps built on a miss", misses)
        yield GaugeMetricFamily("undistort_maps_cache_bytes", "bytes held by the maps cache", size)
        yield GaugeMetricFamily(
            "undistort_maps_cache_entries", "entries in the maps cache", entries
        )
        yield GaugeMetricFamily(
            "undistort_table_pool_idle_bytes",
            "bytes of dropped table buffers kept for reuse (UNDISTORT_TABLE_POOL_BYTES)",
            TABLE_POOL.idle_bytes(),
        )


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "undistort_http_requests",
            "HTTP requests by method, route and status",
            ["method", "route", "status"],
            registry=self.registry,
        )
        self.latency = Histogram(
            "undistort_http_request_seconds",
            "HTTP request latency by method and route",
            ["method", "route"],
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
            registry=self.registry,
        )
        self.jobs = Counter(
            "undistort_calibration_jobs",
            "job events, calibrations and queued verifications (queued, succeeded, rejected, "
            "failed, cancelled, timed_out, retried; "
            "died: its worker process died; stopped: a worker ended for a job cancelled or "
            "deleted; requeued: taken over from "
            "a lost server; released: put back by a stopping server)",
            ["event"],
            registry=self.registry,
        )
        self.verdicts = Counter(
            "undistort_calibration_verdicts",
            "finished calibrations by the quality gate's verdict (pass, warn, fail)",
            ["verdict"],
            registry=self.registry,
        )
        self.verifications = Counter(
            "undistort_verifications",
            "drift checks (POST /cameras/{id}/verify, answered at once or as a job) by verdict",
            ["verdict"],
            registry=self.registry,
        )
        self.jobs_running = Gauge(
            "undistort_calibration_jobs_pending",
            "jobs (calibrations, verifications) running in this server's worker processes",
            registry=self.registry,
        )
        self.jobs_queued = Gauge(
            "undistort_calibration_jobs_queued",
            "jobs waiting in the queue (the database's, for every server)",
            registry=self.registry,
        )

    def watch_queue(self, queued: Callable[[], int]) -> None:
        """Report the queue's length (NaN while the database does not answer)."""

        def length() -> float:
            try:
                return float(queued())
            except Exception:
                return math.nan

        self.jobs_queued.set_function(length)

    def watch_cache(self, stats: Callable[[], tuple[int, int, int, int]]) -> None:
        self.registry.register(_CacheCollector(stats))

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        self.requests.labels(method, route, str(status)).inc()
        self.latency.labels(method, route).observe(seconds)

    def render(self) -> bytes:
        return generate_latest(self.registry)
