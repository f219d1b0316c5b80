"""Jobs queued in the database: when a job was queued and started, and its lease.

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

TZ = sa.DateTime(timezone=True)


def upgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.add_column(sa.Column("queued_at", TZ, nullable=True))
        batch.add_column(sa.Column("started_at", TZ, nullable=True))
        batch.add_column(sa.Column("lease_expires_at", TZ, nullable=True))
    op.execute("UPDATE calibrations SET queued_at = updated_at")
    with op.batch_alter_table("calibrations") as batch:
        batch.alter_column("queued_at", existing_type=TZ, nullable=False)


def downgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.drop_column("lease_expires_at")
        batch.drop_column("started_at")
        batch.drop_column("queued_at")
