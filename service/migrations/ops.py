"""Schema operations that several revisions make, each written once.

A released revision must migrate the same way forever, so a helper here never
changes what it does once a revision calls it: a new need gets a new helper.
Columns are changed in ``op.batch_alter_table`` blocks, which on SQLite (no
``ALTER COLUMN``) copy the table and on PostgreSQL are plain ``ALTER TABLE``.
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa
from alembic import op

#: The type of every timestamp column: timezone-aware.
TZ = sa.DateTime(timezone=True)


def owned_by(name: str, type_: Any, parent: str, **column: Any) -> sa.Column[Any]:
    """A column naming its row's parent (``parent`` is ``"table.column"``); deleting
    the parent deletes the row (``ON DELETE CASCADE``)."""
    return sa.Column(name, type_, sa.ForeignKey(parent, ondelete="CASCADE"), **column)


def add_filled_column(table: str, name: str, type_: Any, fill: str) -> None:
    """Add the NOT NULL column ``name`` to a table that may hold rows: it is added
    nullable, set to the SQL expression ``fill`` in every row, then made NOT NULL."""
    with op.batch_alter_table(table) as batch:
        batch.add_column(sa.Column(name, type_, nullable=True))
    op.execute(f"UPDATE {table} SET {name} = {fill}")
    with op.batch_alter_table(table) as batch:
        batch.alter_column(name, existing_type=type_, nullable=False)


def drop_columns(table: str, *names: str) -> None:
    """Drop the columns ``names`` of ``table`` (in that order, one table copy on SQLite)."""
    with op.batch_alter_table(table) as batch:
        for name in names:
            batch.drop_column(name)
