"""The runner's submit, retry and cancel: the store's write and the event the metrics count."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.errors import QueueFullError
from service.jobs import JobRunner
from service.migrations import upgrade
from service.options import CalibrationOptions
from service.records import CANCELLED, QUEUED, Upload
from service.store import Store
from tests.support.service import make_settings


def test_submit_cancel_retry_are_counted(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, max_queued_jobs=1, job_retry_after_seconds=9)
    store = Store(settings.url)
    upgrade(store.engine)
    store.create_camera("c")
    runner = JobRunner(store, settings)  # not started: nothing claims the job
    events: list[tuple[str, str]] = []
    runner.on_event = lambda cid, event: events.append((cid, event))
    try:
        options = CalibrationOptions.from_dict({"pattern": "9x6", "square_size": 1.0})
        job = runner.submit("c", options, "images", [Upload("a.png", b"a")])
        assert store.get_job(job.id).status == QUEUED
        with pytest.raises(QueueFullError) as full:  # held to the settings' bounds
            runner.submit("c", options, "images", [Upload("b.png", b"b")])
        assert full.value.retry_after == 9
        assert runner.cancel(job.id).status == CANCELLED
        assert runner.retry(job.id).status == QUEUED
        assert events == [(job.id, "queued"), (job.id, "cancelled"), (job.id, "retried")]
    finally:
        runner.stop()
        store.close()
