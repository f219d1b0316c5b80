"""Detections are keyed by the whole target description, not a chessboard pattern.

A ChArUco board's description (kind, squares, dictionary, marker/square ratio)
does not fit the 16 characters of ``detections.pattern``; the column becomes
``detections.target`` (128 characters), and the chessboard rows stored so far
(``"9x6"``) get the description their target has now (``"chessboard 9x6"``),
so a refit still finds them.

Revision ID: 0004
Revises: 0003
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"


def _rename(old: str, new: str, length: int, new_length: int) -> None:
    """Rename the key column ``old`` of ``detections`` to ``new``, resizing its string."""
    with op.batch_alter_table("detections") as batch:
        batch.alter_column(
            old,
            new_column_name=new,
            existing_type=sa.String(length),
            type_=sa.String(new_length),
            existing_nullable=False,
        )


def upgrade() -> None:
    _rename("pattern", "target", 16, 128)
    op.execute("UPDATE detections SET target = 'chessboard ' || target")


def downgrade() -> None:
    op.execute("DELETE FROM detections WHERE target NOT LIKE 'chessboard %'")
    op.execute("UPDATE detections SET target = substr(target, 12)")
    _rename("target", "pattern", 128, 16)
