"""Jobs queued in the database: when a job was queued and started, and its lease.

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

from service.migrations.ops import TZ, add_filled_column, drop_columns

revision = "0003"
down_revision = "0002"


def upgrade() -> None:
    # jobs stored so far were queued when they were last updated
    add_filled_column("calibrations", "queued_at", TZ, "updated_at")
    op.add_column("calibrations", sa.Column("started_at", TZ, nullable=True))
    op.add_column("calibrations", sa.Column("lease_expires_at", TZ, nullable=True))


def downgrade() -> None:
    drop_columns("calibrations", "lease_expires_at", "started_at", "queued_at")
