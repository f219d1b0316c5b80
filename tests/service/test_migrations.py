"""Every migration taken down and up again, on SQLite and PostgreSQL.

Each downgrade must give back the schema its revision's upgrade made (read by
SQLAlchemy's inspector: columns, types, keys, indexes).
"""

from __future__ import annotations

from typing import Any

from alembic import command
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect

from service.migrations import alembic_config, upgrade
from service.store import Store


def revisions() -> list[str]:
    """The revision ids, oldest first."""
    script = ScriptDirectory.from_config(alembic_config())
    return [s.revision for s in reversed(list(script.walk_revisions()))]


def downgrade(engine: Engine, revision: str) -> None:
    cfg = alembic_config()
    with engine.begin() as conn:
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
