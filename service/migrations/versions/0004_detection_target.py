"""Detections are keyed by the whole target description, not a chessboard pattern.

A ChArUco board's description (kind, squares, dictionary, marker/square ratio)
does not fit the 16 characters of ``detections.pattern``; the column becomes
``detections.target`` (128 characters), and the chessboard rows stored so far
(``"9x6"``) get the description their target has now (``"chessboard 9x6"``),
so a refit still finds them.

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("detections") as batch:
        batch.alter_column(
            "pattern",
            new_column_name="target",
            existing_type=sa.String(16),
            type_=sa.String(128),
            existing_nullable=False,
        )
    op.execute("UPDATE detections SET target = 'chessboard ' || target")


def downgrade() -> None:
    op.execute("DELETE FROM detections WHERE target NOT LIKE 'chessboard %'")
    op.execute("UPDATE detections SET target = substr(target, 12)")
    with op.batch_alter_table("detections") as batch:
        batch.alter_column(
            "target",
            new_column_name="pattern",
            existing_type=sa.String(128),
            type_=sa.String(16),
            existing_nullable=False,
        )
