"""The store on SQLite and PostgreSQL: transactions, version numbering, inputs, jobs.

Job statuses are compared with their wire values ("queued", "running", ...), the
vocabulary the HTTP API documents, not with the constants the store itself uses.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psycopg
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import event, text

from service.db import Base
from service.errors import ConflictError, NotFoundError, QueueFullError, TooManyJobsError
from service.migrations import upgrade
from service.options import CalibrationOptions
from service.records import (
    RELEASED_STAGE,
    TAKEN_OVER_STAGE,
    Claim,
    QueueLimits,
    Upload,
)
from service.store import Store
from tests.support.service import snapshot


def test_migrations_match_the_tables(store: Store) -> None:
    with store.engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []


def test_migrating_twice_changes_nothing(store: Store) -> None:
    store.create_camera("a")
    before = snapshot(store)
    upgrade(store.engine)
    assert snapshot(store) == before


def test_migration_keys_old_chessboard_detections_by_target(db_url: str) -> None:
    """Detections stored under a chessboard pattern ("9x6", before other targets) are
    found by the target description after migration 0004."""
    store = Store(db_url)
    upgrade(store.engine, "0003")
    with store.engine.begin() as conn:
        conn.execute(
            text("INSERT INTO blobs (sha256, size, data) VALUES ('ab', 1, :d)"), {"d": b"x"}
        )
        conn.execute(
            text("INSERT INTO detections (sha256, pattern, result) VALUES ('ab', '9x6', :r)"),
            {"r": '{"corners": null}'},
        )
    upgrade(store.engine)
    assert store.get_detection("ab", "chessboard 9x6") == {"corners": None}
    long_key = "charuco 12x9 DICT_APRILTAG_36H11 m/s=0.733333"  # longer than the old 16
    store.put_detection("ab", long_key, {"corners": None})
    assert store.get_detection("ab", long_key) == {"corners": None}
    store.close()


def test_concurrent_migrations_run_once(db_url: str) -> None:
    from alembic.script import ScriptDirectory

    from service.migrations import alembic_config

    stores = [Store(db_url) for _ in range(3)]
    try:
        run_together(lambda k: upgrade(stores[k].engine), len(stores))
        head = ScriptDirectory.from_config(alembic_config()).get_current_head()
        with stores[0].engine.connect() as conn:
            # one version row, at the head, and the tables exactly the metadata's
            context = MigrationContext.configure(conn)
            assert context.get_current_heads() == (head,)
            assert compare_metadata(context, Base.metadata) == []
            assert conn.exec_driver_sql("SELECT count(*) FROM alembic_version").scalar() == 1
        # and every store works on the one schema: a write of one is read by another
        stores[0].create_camera("ok")
        assert [c.id for c in stores[2].list_cameras()] == ["ok"]
    finally:
        for s in stores:
            s.close()


def test_camera_lifecycle(store: Store) -> None:
    cam = store.create_camera("line3-cam1", "left")
    assert (cam.id, cam.description, cam.active_version) == ("line3-cam1", "left", None)
    with pytest.raises(ConflictError):
        store.create_camera("line3-cam1")
    assert [c.id for c in store.list_cameras()] == ["line3-cam1"]
    store.delete_camera("line3-cam1")
    with pytest.raises(NotFoundError):
        store.get_camera("line3-cam1")
    with pytest.raises(NotFoundError):
        store.delete_camera("line3-cam1")


def test_versions_are_numbered_and_activatable(store: Store) -> None:
    store.create_camera("c")
    with pytest.raises(NotFoundError, match="no profile yet"):
        store.get_profile("c")
    v1 = store.add_profile_version("c", '{"a": 1}', "import")
    v2 = store.add_profile_version("c", '{"a": 2}', "import")
    assert (v1.version, v2.version) == (1, 2)
    assert store.get_profile("c").version == 2
    store.activate("c", 1)
    active = store.get_profile("c")
    assert (active.version, active.document, active.active) == (1, '{"a": 1}', True)
    assert store.get_profile("c", 2).active is False
    with pytest.raises(NotFoundError, match="no profile version 7"):
        store.activate("c", 7)
    # a new version becomes the active one again
    assert store.add_profile_version("c", "{}", "import").version == 3
    assert store.get_camera("c").active_version == 3


def _in_transaction(dbapi_conn: Any) -> bool:
    """Whether the driver's connection has a transaction open (sqlite3 or psycopg)."""
    info = getattr(dbapi_conn, "info", None)
    if info is not None and hasattr(info, "transaction_status"):
        return info.transaction_status != psycopg.pq.TransactionStatus.IDLE
    return bool(dbapi_conn.in_transaction)


def test_the_profile_is_read_in_one_statement_outside_a_transaction(store: Store) -> None:
    """get_profile serves every maps, image and points request, so it is one statement
    with no BEGIN or ROLLBACK around it. The driver itself says whether a
    transaction was open (the ORM path it replaced opened one), and the record is what
    the ORM reads (list_versions)."""
    store.create_camera("c")
    store.add_profile_version("c", '{"a": 1}', "import")
    store.add_profile_version("c", '{"a": 2}', "import")
    store.activate("c", 1)
    seen: list[tuple[str, bool]] = []

    def after(conn: Any, cursor: Any, statement: str, *args: Any) -> None:
        seen.append(
            (statement.split()[0].upper(), _in_transaction(conn.connection.dbapi_connection))
        )

    event.listen(store.engine, "after_cursor_execute", after)
    try:
        active, second = store.get_profile("c"), store.get_profile("c", 2)
    finally:
        event.remove(store.engine, "after_cursor_execute", after)
    assert seen == [("SELECT", False), ("SELECT", False)]
    by_orm = {v.version: v for v in store.list_versions("c")}
    assert active == by_orm[1] and second == by_orm[2]
    assert active.active and not second.active
    with store.engine.connect() as conn:  # other connections still begin as before
        conn.execute(text("SELECT 1"))
        assert _in_transaction(conn.connection.dbapi_connection)


def test_concurrent_versions_have_no_gap_or_duplicate(db_url: str, store: Store) -> None:
    store.create_camera("c")
    others = [Store(db_url) for _ in range(4)]

    def add(k: int) -> None:
        for n in range(5):
            others[k].add_profile_version("c", f'{{"k": {n}}}', "import")

    run_together(add, len(others))
    for s in others:
        s.close()
    assert [v.version for v in store.list_versions("c")] == list(range(1, 21))
    assert store.get_camera("c").active_version == 20


def _job(store: Store, camera: str = "c", limits: QueueLimits | None = None) -> str:
    uploads = [Upload("a.png", b"first"), Upload("b.png", b"second"), Upload("c.png", b"first")]
    job = store.create_job(
        camera,
        CalibrationOptions.from_dict({"pattern": "9x6", "square_size": 1.0}),
        "images",
        uploads,
        limits=limits,
    )
    return job.id


def _claim(store: Store, server_id: str, lease: float = 60.0) -> Claim:
    claim = store.claim_next(server_id, lease)
    assert claim is not None
    return claim


def test_inputs_are_stored_by_sha256_once(store: Store) -> None:
    store.create_camera("c")
    cid = _job(store)
    job = store.get_job(cid)
    assert job.status == "queued" and job.progress_total == 3
    assert [i.name for i in job.inputs] == ["a.png", "b.png", "c.png"]
    assert job.inputs[0].sha256 == job.inputs[2].sha256 != job.inputs[1].sha256
    assert [i.data for i in store.load_inputs(cid)] == [b"first", b"second", b"first"]
    assert len(snapshot(store)["blobs"]) == 2


def test_refit_reuses_inputs_without_upload(store: Store) -> None:
    store.create_camera("c")
    cid = _job(store)
    refit = store.create_job("c", CalibrationOptions(model="r2r4"), "images", inputs_from=cid)
    assert [i.sha256 for i in refit.inputs] == [i.sha256 for i in store.get_job(cid).inputs]
    store.create_camera("d")
    with pytest.raises(NotFoundError):
        store.create_job("d", CalibrationOptions(), "images", inputs_from=cid)


def test_detections_are_kept_per_image_and_pattern(store: Store) -> None:
    store.create_camera("c")
    cid = _job(store)
    sha = store.get_job(cid).inputs[0].sha256
    assert store.get_detection(sha, "chessboard 9x6") is None
    store.put_detection(sha, "chessboard 9x6", {"name": "a.png", "corners": [[1.0, 2.0]]})
    store.put_detection(
        sha, "chessboard 9x6", {"name": "again"}
    )  # first one wins: deterministic anyway
    assert store.get_detection(sha, "chessboard 9x6") == {"name": "a.png", "corners": [[1.0, 2.0]]}
    assert store.get_detection(sha, "chessboard 7x5") is None
    assert len(store.get_job(cid).detections) == 1


def test_success_writes_result_and_version_together(store: Store) -> None:
    store.create_camera("c")
    sid = store.register_server()
    cid = _job(store)
    claim = _claim(store, sid)
    assert claim == Claim(cid, sid, 1)
    assert store.claim_next(sid, 60) is None  # claimed once, and nothing else is queued
    store.set_progress(claim, "detecting", 2, 3, 0.2)
    job = store.get_job(cid)
    assert (job.status, job.stage, job.progress_done, job.attempts) == (
        "running",
        "detecting",
        2,
        1,
    )
    assert job.server_id == sid and job.started_at is not None
    # another attempt's claim (the job taken over meanwhile) writes nothing
    stale = Claim(cid, sid, 0)
    assert store.succeed(stale, {"rms": 0.1}, "{}") is None and not store.fail(stale, "x")
    store.set_progress(stale, "stale", 0, 3, 0.0)
    assert store.get_job(cid).stage == "detecting"
    assert store.succeed(claim, {"rms": 0.1}, '{"p": 1}') == 1
    job = store.get_job(cid)
    assert (job.status, job.result, job.profile_version) == ("succeeded", {"rms": 0.1}, 1)
    assert store.get_profile("c").calibration_id == cid
    assert store.held([claim]) == set()


def test_rejected_job_stores_its_version_without_activating_it(store: Store) -> None:
    store.create_camera("c")
    sid = store.register_server()
    _job(store)
    assert store.succeed(_claim(store, sid), {"rms": 0.1}, '{"p": 1}') == 1
    bad = _job(store)
    claim = _claim(store, sid)
    assert store.succeed(claim, {"rms": 7.0}, '{"p": 2}', rejected="verdict fail: rms") == 2
    job = store.get_job(bad)
    assert (job.status, job.profile_version, job.error) == ("rejected", 2, "verdict fail: rms")
    assert store.get_profile("c").version == 1  # the active profile is unchanged
    assert store.get_profile("c", 2).document == '{"p": 2}'  # kept for inspection
    with pytest.raises(ConflictError, match=f"{bad}.*force"):
        store.activate("c", 2)
    assert store.get_profile("c").version == 1
    assert store.activate("c", 2, force=True).active
    assert store.activate("c", 1).active  # rolling back needs no force
    with pytest.raises(ConflictError, match="only a failed or cancelled one"):
        store.requeue(bad, sid)


def test_failed_job_is_requeued_from_stored_inputs(store: Store) -> None:
    store.create_camera("c")
    sid = store.register_server()
    cid = _job(store)
    with pytest.raises(ConflictError):
        store.requeue(cid)
    assert store.fail(_claim(store, sid), "no board")
    job = store.get_job(cid)
    assert (job.status, job.error) == ("failed", "no board")
    again = store.requeue(cid)
    assert (again.status, again.error, again.attempts, again.server_id) == ("queued", None, 1, None)
    assert [i.data for i in store.load_inputs(cid)] == [b"first", b"second", b"first"]
    assert _claim(store, sid).attempt == 2


def test_the_queue_is_first_in_first_out(store: Store) -> None:
    store.create_camera("c")
    sid = store.register_server()
    cids = [_job(store) for _ in range(3)]
    assert [_claim(store, sid).cid for _ in cids] == cids
    assert store.claim_next(sid, 60) is None


def test_concurrent_claims_take_each_job_once(db_url: str, store: Store) -> None:
    """Four servers claiming at once from twelve jobs: every job exactly once (SKIP LOCKED
    on PostgreSQL, the write lock on SQLite)."""
    store.create_camera("c")
    cids = {_job(store) for _ in range(12)}
    others = [Store(db_url) for _ in range(4)]
    sids = [s.register_server() for s in others]
    got: list[list[Claim]] = [[] for _ in others]

    def claim(k: int) -> None:
        while (c := others[k].claim_next(sids[k], 60)) is not None:
            got[k].append(c)

    run_together(claim, len(others))
    for s in others:
        s.close()
    claimed = [c.cid for claims in got for c in claims]
    assert sorted(claimed) == sorted(cids)  # all of them, none twice
    assert all(c.attempt == 1 for claims in got for c in claims)
    assert {store.get_job(c).status for c in cids} == {"running"}


def test_jobs_of_a_lost_server_are_taken_over_then_failed_after_the_last_attempt(
    store: Store,
) -> None:
    store.create_camera("c")
    alive, gone = store.register_server(), store.register_server()
    cid = _job(store)
    mine = _job(store)
    claim = _claim(store, gone)
    assert _claim(store, alive).cid == mine
    assert store.reap(lease_seconds=60, max_attempts=2).requeued == []  # all leases fresh
    store.unregister_server(gone)  # as the reaper does once its heartbeat is stale
    reaped = store.reap(lease_seconds=60, max_attempts=2)
    assert (reaped.requeued, reaped.failed) == ([cid], [])
    job = store.get_job(cid)
    assert (job.status, job.stage, job.server_id, job.attempts) == (
        "queued",
        TAKEN_OVER_STAGE,
        None,
        1,
    )
    assert store.succeed(claim, {}, "{}") is None  # the lost claim can no longer finish it
    # the second attempt's lease runs out although its server is alive (its heartbeat
    # stopped renewing it): that was the last attempt
    second = _claim(store, alive, lease=-1.0)
    assert second == Claim(cid, alive, 2)
    reaped = store.reap(lease_seconds=60, max_attempts=2)
    assert (reaped.requeued, reaped.failed) == ([], [cid])
    job = store.get_job(cid)
    assert job.status == "failed" and "gave up after 2 attempts" in (job.error or "")
    assert store.get_job(mine).status == "running"  # a live lease is left alone


def test_a_manual_retry_gives_the_job_its_automatic_restarts_again(store: Store) -> None:
    # The reaper gave up on the job after max_attempts lost starts; retried by
    # hand it gets max_attempts starts again, while attempts keeps counting (it
    # names the claim: the earlier attempts' workers can no longer write).
    store.create_camera("c")
    sid = store.register_server()
    cid = _job(store)
    first = _claim(store, sid, lease=-1.0)  # each lease expired at once: the server hung
    store.reap(lease_seconds=60, max_attempts=2)
    second = _claim(store, sid, lease=-1.0)
    assert store.reap(lease_seconds=60, max_attempts=2).failed == [cid]
    store.requeue(cid)
    third = _claim(store, sid, lease=-1.0)
    assert third == Claim(cid, sid, 3)
    reaped = store.reap(lease_seconds=60, max_attempts=2)
    assert (reaped.requeued, reaped.failed) == ([cid], [])  # 1 start since the retry
    assert store.succeed(first, {}, "{}") is None and store.succeed(second, {}, "{}") is None
    assert store.succeed(third, {}, "{}") is None  # taken back from its server
    _claim(store, sid, lease=-1.0)
    assert store.reap(lease_seconds=60, max_attempts=2).failed == [cid]
    job = store.get_job(cid)
    assert job.attempts == 4
    assert "gave up after 2 attempts since its last retry" in (job.error or "")


def test_migration_gives_stored_jobs_no_retry_yet(db_url: str) -> None:
    """A job stored before migration 0006 counts all its attempts against the limit."""
    store = Store(db_url)
    upgrade(store.engine, "0005")
    store.create_camera("c")  # the cameras table is as in 0005
    now = "2026-12-18 00:00:00"
    with store.engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO calibrations (id, kind, camera_id, status, options, input_kind, "
                "stage, progress_done, progress_total, fraction, attempts, server_id, "
                "created_at, updated_at, queued_at, lease_expires_at) VALUES ('j1', "
                "'calibration', 'c', 'running', '{}', 'images', 'detecting', 0, 0, 0.0, 2, "
                "'gone', :t, :t, :t, :t)"
            ),
            {"t": now},
        )
    upgrade(store.engine)
    assert store.reap(lease_seconds=60, max_attempts=2).failed == ["j1"]
    assert "gave up after 2 attempts (" in (store.get_job("j1").error or "")
    store.close()


def test_leases_are_renewed_for_held_claims_only(store: Store) -> None:
    store.create_camera("c")
    sid = store.register_server()
    _job(store)
    claim = _claim(store, sid, lease=-1.0)  # expired at once
    store.renew_leases([claim], 60)
    assert store.reap(lease_seconds=60, max_attempts=3).requeued == []
    store.renew_leases([Claim(claim.cid, sid, 7)], -1.0)  # not its claim: no effect
    assert store.reap(lease_seconds=60, max_attempts=3).requeued == []
    assert store.held([claim, Claim(claim.cid, "other", 1)]) == {claim.cid}


def test_a_stopping_server_puts_its_running_jobs_back(store: Store) -> None:
    store.create_camera("c")
    store.create_camera("d")
    sid, other = store.register_server(), store.register_server()
    deleted, kept, theirs = _job(store, "d"), _job(store), _job(store)
    _claim(store, sid), _claim(store, sid), _claim(store, other)
    store.delete_camera("d")  # a running job of a deleted camera is simply gone
    assert store.release(sid) == [kept]
    job = store.get_job(kept)
    assert (job.status, job.stage, job.server_id) == ("queued", RELEASED_STAGE, None)
    assert store.get_job(theirs).status == "running"
    with pytest.raises(NotFoundError):
        store.get_job(deleted)


def test_cancel_queued_and_running_jobs(store: Store) -> None:
    store.create_camera("c")
    sid = store.register_server()
    running, queued = _job(store), _job(store)
    claim = _claim(store, sid)
    for cid in (queued, running):
        job = store.cancel(cid)
        assert (job.status, job.error) == ("cancelled", "cancelled by request")
        with pytest.raises(ConflictError, match="only a queued or running one"):
            store.cancel(cid)
    assert store.held([claim]) == set()  # its server stops the worker
    assert store.succeed(claim, {}, "{}") is None and store.get_camera("c").versions == 0
    assert store.claim_next(sid, 60) is None
    assert store.requeue(queued).status == "queued"  # a cancelled job can be retried
    with pytest.raises(NotFoundError):
        store.cancel("0" * 32)


def test_queue_bounds_per_camera_and_overall(store: Store) -> None:
    store.create_camera("c")
    store.create_camera("d")
    limits = QueueLimits(max_queued=3, max_per_camera=2, retry_after=7)
    sid = store.register_server()
    first = _job(store, limits=limits)
    _job(store, limits=limits)
    with pytest.raises(TooManyJobsError, match=r"limit .* is 2") as many:
        _job(store, limits=limits)
    assert many.value.retry_after == 7
    _job(store, "d", limits=limits)
    with pytest.raises(QueueFullError, match="3 jobs queued") as full:
        _job(store, "d", limits=limits)
    assert full.value.retry_after == 7 and full.value.status == 503
    store.fail(_claim(store, sid), "done")  # a finished job frees both bounds
    _job(store, "d", limits=limits)
    with pytest.raises(QueueFullError):
        store.requeue(first, limits)
    assert len(snapshot(store)["calibrations"]) == 4  # the refused ones stored nothing


def test_delete_camera_removes_everything_it_owned(store: Store) -> None:
    store.create_camera("c")
    store.create_camera("keep")
    cid = _job(store)
    sha = store.get_job(cid).inputs[0].sha256
    store.put_detection(sha, "chessboard 9x6", {"corners": None})
    store.add_profile_version("c", "{}", "import")
    store.create_job("keep", CalibrationOptions(), "images", [Upload("x.png", b"second")])
    store.delete_camera("c")
    snap = snapshot(store)
    assert [r[0] for r in snap["cameras"]] == ["keep"]
    assert snap["profile_versions"] == [] and snap["detections"] == []
    assert len(snap["calibrations"]) == 1 and len(snap["blobs"]) == 1  # "second" still used
    with pytest.raises(NotFoundError):
        store.get_job(cid)


def test_a_server_given_up_for_gone_registers_again(store: Store) -> None:
    sid = store.register_server()
    store.reap(lease_seconds=-1, max_attempts=3)  # everyone looks gone
    store.heartbeat(sid)
    store.create_camera("c")
    _job(store)
    claim = _claim(store, sid)
    assert store.reap(lease_seconds=60, max_attempts=3).requeued == []
    assert store.held([claim]) == {claim.cid}


def test_concurrent_uploads_of_one_image_store_it_once(db_url: str, store: Store) -> None:
    others = [Store(db_url) for _ in range(4)]
    for k in range(len(others)):
        store.create_camera(f"c{k}")

    def upload(k: int) -> None:
        for _ in range(3):
            others[k].create_job(
                f"c{k}", CalibrationOptions(), "images", [Upload("same.png", b"same bytes")]
            )

    run_together(upload, len(others))
    for s in others:
        s.close()
    snap = snapshot(store)
    assert len(snap["blobs"]) == 1 and len(snap["calibrations"]) == 12


def run_together(work: Callable[[int], None], n: int) -> None:
    """Run ``work(0) .. work(n - 1)`` in n threads released at once; re-raise the first error."""
    errors: list[BaseException] = []
    barrier = threading.Barrier(n)

    def run(k: int) -> None:
        try:
            barrier.wait(10)
            work(k)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert errors == []


def test_sqlite_connections_wait_for_locks_in_wal_mode(tmp_path: Path) -> None:
    # Concurrent writers queue on the busy timeout (BEGIN IMMEDIATE, WAL) instead of
    # failing with "database is locked"; every pooled connection is set up the same.
    from sqlalchemy import text

    from service.db import SQLITE_BUSY_SECONDS

    url = f"sqlite:///{tmp_path / 'store.sqlite3'}"
    first, second = Store(url), Store(url)
    try:
        upgrade(first.engine)
        for s in (first, second):
            with s.engine.connect() as conn:
                assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
                busy = conn.execute(text("PRAGMA busy_timeout")).scalar()
                assert busy == int(SQLITE_BUSY_SECONDS * 1000)
                assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
        # a writer holding the lock (here a plain sqlite3 connection's BEGIN IMMEDIATE)
        # makes the store wait, not fail: it commits after the lock is let go
        held = sqlite3.connect(tmp_path / "store.sqlite3", isolation_level=None)
        try:
            held.execute("BEGIN IMMEDIATE")
            done: list[str] = []
            writer = threading.Thread(target=lambda: done.append(second.create_camera("w").id))
            writer.start()
            writer.join(0.5)
            assert writer.is_alive() and done == []  # waiting on the write lock
            held.execute("COMMIT")
        finally:
            held.close()
        writer.join(30)
        assert done == ["w"]
    finally:
        first.close()
        second.close()


def test_verifications_of_either_rule_are_stored_and_read(store: Store) -> None:
    # migration 0007: a model-rule check has no threshold and may be inconclusive (12
    # characters); a check stored before it (max_rms rule, a threshold) still reads
    store.create_camera("cam")
    old = {"verdict": "pass", "rms": 0.2, "max_rms_px": 1.0, "worst": {}, "views": []}
    new = {"verdict": "inconclusive", "rule": "model", "rms": 0.2, "max_rms_px": None}
    first = store.add_verification("cam", 1, "points", old)
    second = store.add_verification("cam", 1, "points", new)
    listed = {v.id: v for v in store.list_verifications("cam")}
    assert (listed[first.id].verdict, listed[first.id].max_rms_px) == ("pass", 1.0)
    assert (listed[second.id].verdict, listed[second.id].max_rms_px) == ("inconclusive", None)
    assert "rule" not in listed[first.id].result  # the API reads it as max_rms
