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

import sqlalchemy as sa

from service.migrations.ops import add_filled_column, drop_columns

revision = "0006"
down_revision = "0005"


def upgrade() -> None:
    add_filled_column("calibrations", "attempts_at_retry", sa.Integer, "0")


def downgrade() -> None:
    drop_columns("calibrations", "attempts_at_retry")
