"""A manual retry gives a job its automatic restarts again.

``attempts`` counts every start of a job and, with ``server_id``, names one
claim, so it only ever grows (a worker of an earlier attempt must never match
a later claim). ``attempts_at_retry`` is its value when the job was last
queued again by hand (``POST /calibrations/{cid}/retry``); the reaper gives up
on a job once ``attempts - attempts_at_retry`` reaches
``UNDISTORT_JOB_MAX_ATTEMPTS``. Jobs stored so far were never retried since
their attempts began: 0.

Revision ID: 0006
Revises: 0005
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.add_column(sa.Column("attempts_at_retry", sa.Integer, nullable=True))
    op.execute("UPDATE calibrations SET attempts_at_retry = 0")
    with op.batch_alter_table("calibrations") as batch:
        batch.alter_column("attempts_at_retry", existing_type=sa.Integer, nullable=False)


def downgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.drop_column("attempts_at_retry")
