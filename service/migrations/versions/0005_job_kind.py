"""One queue for two kinds of job: calibrations and verifications.

A verification too large to answer at once (``POST /cameras/{id}/verify``
with more images than ``UNDISTORT_VERIFY_SYNC_MAX_IMAGES``) is queued in the
``calibrations`` table like a calibration, and run by the same workers under
the same leases; ``kind`` says which it is. The jobs stored so far are
calibrations.

Revision ID: 0005
Revises: 0004
"""

import sqlalchemy as sa
from alembic import op

from service.migrations.ops import add_filled_column, drop_columns

revision = "0005"
down_revision = "0004"


def upgrade() -> None:
    add_filled_column("calibrations", "kind", sa.String(16), "'calibration'")


def downgrade() -> None:
    # A verification job is not a calibration: it cannot be kept in the older schema.
    op.execute(
        "DELETE FROM calibration_inputs WHERE calibration_id IN "
        "(SELECT id FROM calibrations WHERE kind <> 'calibration')"
    )
    op.execute("DELETE FROM calibrations WHERE kind <> 'calibration'")
    drop_columns("calibrations", "kind")
