"""One queue for two kinds of job: calibrations and verifications.

A verification too large to answer at once (``POST /cameras/{id}/verify``
with more images than ``UNDISTORT_VERIFY_SYNC_MAX_IMAGES``) is queued in the
``calibrations`` table like a calibration, and run by the same workers under
the same leases; ``kind`` says which it is. The jobs stored so far are
calibrations.

Revision ID: 0005
Revises: 0004
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.add_column(sa.Column("kind", sa.String(16), nullable=True))
    op.execute("UPDATE calibrations SET kind = 'calibration'")
    with op.batch_alter_table("calibrations") as batch:
        batch.alter_column("kind", existing_type=sa.String(16), nullable=False)


def downgrade() -> None:
    # A verification job is not a calibration: it cannot be kept in the older schema.
    op.execute(
        "DELETE FROM calibration_inputs WHERE calibration_id IN "
        "(SELECT id FROM calibrations WHERE kind <> 'calibration')"
    )
    op.execute("DELETE FROM calibrations WHERE kind <> 'calibration'")
    with op.batch_alter_table("calibrations") as batch:
        batch.drop_column("kind")
