"""Every migration taken down and up again, on SQLite and PostgreSQL.

Each downgrade must give back the schema its revision's upgrade made (read by
SQLAlchemy's inspector: columns, types, keys, indexes), and the rows of a queued
calibration must come back through the revisions that drop and refill its columns
and copy its table (on SQLite: the copy must not delete the job's inputs).
"""

from __future__ import annotations

import hashlib
from typing import Any

from alembic import command
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect, text

from service.migrations import alembic_config, migrating, upgrade
from service.options import CalibrationOptions
from service.records import Upload
from service.store import Store
from tests.support.service import snapshot

NOW = "2026-12-18 00:00:00"
SHA = hashlib.sha256(b"x").hexdigest()


def revisions() -> list[str]:
    """The revision ids, oldest first."""
    script = ScriptDirectory.from_config(alembic_config())
    return [s.revision for s in reversed(list(script.walk_revisions()))]


def downgrade(engine: Engine, revision: str) -> None:
    """Take the database down to ``revision`` as :func:`upgrade` takes it up."""
    with migrating(engine) as conn:
        cfg = alembic_config()
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, revision)


def schema(engine: Engine) -> dict[str, Any]:
    """Every table's columns, primary key, foreign keys and indexes."""
    insp = inspect(engine)
    return {
        name: (
            [(c["name"], str(c["type"]), c["nullable"]) for c in insp.get_columns(name)],
            insp.get_pk_constraint(name)["constrained_columns"],
            sorted(
                (f["constrained_columns"], f["referred_table"], f["options"].get("ondelete"))
                for f in insp.get_foreign_keys(name)
            ),
            sorted(
                (i["name"], i["column_names"], bool(i["unique"])) for i in insp.get_indexes(name)
            ),
        )
        for name in sorted(insp.get_table_names())
        if name != "alembic_version"
    }


def test_every_downgrade_gives_back_the_schema_before_its_upgrade(db_url: str) -> None:
    store = Store(db_url)
    ids = revisions()
    assert ids[0] == "0001" and len(ids) >= 7
    made = {}
    for revision in ids:
        upgrade(store.engine, revision)
        made[revision] = schema(store.engine)
    assert len({repr(s) for s in made.values()}) == len(ids)  # each revision changes something
    for revision in reversed(ids[:-1]):
        downgrade(store.engine, revision)
        assert schema(store.engine) == made[revision], f"down to {revision}"
    downgrade(store.engine, "base")
    assert schema(store.engine) == {}
    upgrade(store.engine)
    assert schema(store.engine) == made[ids[-1]]
    store.close()


def test_a_queued_calibration_comes_back_up_from_the_first_revision(db_url: str) -> None:
    """0003, 0005 and 0006 drop columns of the job on the way down and fill them on the way
    up (queued when last updated, a calibration, never retried): a fresh job reads the same.
    0004 renames the detection key back to a chessboard pattern and again."""
    store = Store(db_url)
    upgrade(store.engine)
    store.create_camera("c", "left")
    options = CalibrationOptions(target={"pattern": "9x6", "square_size": 1.0})
    job = store.create_job("c", options, "images", [Upload("a.png", b"png")])
    store.put_detection(store.load_inputs(job.id)[0].sha256, "chessboard 9x6", {"corners": None})
    before = snapshot(store)
    downgrade(store.engine, "0001")
    upgrade(store.engine)
    assert snapshot(store) == before
    assert store.get_job(job.id).options == options.to_dict()
    store.close()


def test_upgrading_keeps_the_inputs_of_jobs_stored_before(db_url: str) -> None:
    """On SQLite 0003, 0005 and 0006 copy ``calibrations``; dropping the old copy with the
    foreign keys on deleted every stored job's inputs (``ON DELETE CASCADE``), so an old
    job could be neither retried nor refitted. PostgreSQL alters the table in place."""
    store = Store(db_url)
    upgrade(store.engine, "0002")
    with store.engine.begin() as conn:
        conn.execute(text("INSERT INTO cameras VALUES ('c', '', :t, NULL)"), {"t": NOW})
        conn.execute(text("INSERT INTO blobs VALUES (:s, 1, :d)"), {"s": SHA, "d": b"x"})
        conn.execute(
            text(
                "INSERT INTO calibrations (id, camera_id, status, options, input_kind, stage, "
                "progress_done, progress_total, fraction, attempts, created_at, updated_at) "
                "VALUES ('j', 'c', 'succeeded', '{}', 'images', 'done', 1, 1, 1.0, 1, :t, :t)"
            ),
            {"t": NOW},
        )
        conn.execute(
            text("INSERT INTO calibration_inputs VALUES ('j', 0, 'a.png', :s)"), {"s": SHA}
        )
    upgrade(store.engine)
    assert [(i.name, i.sha256) for i in store.load_inputs("j")] == [("a.png", SHA)]
    assert store.get_job("j").status == "succeeded"
    store.close()
