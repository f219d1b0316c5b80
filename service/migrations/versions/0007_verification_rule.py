"""Drift checks decided by the model rule: an ``inconclusive`` verdict, no threshold.

The default decision of a verification now compares the residuals with what the
profile's calibration predicts (``calib.checks.drift``): its verdict may be
``inconclusive`` (12 characters, past the old ``String(8)``), and it has no fixed
threshold, so ``max_rms_px`` may be NULL. Stored checks keep their threshold
and read as decided by the ``max_rms`` rule.

Revision ID: 0007
Revises: 0006
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"


def upgrade() -> None:
    with op.batch_alter_table("verifications") as batch:
        batch.alter_column(
            "verdict", existing_type=sa.String(8), type_=sa.String(16), existing_nullable=False
        )
        batch.alter_column("max_rms_px", existing_type=sa.Float, nullable=True)


def downgrade() -> None:
    op.execute("UPDATE verifications SET max_rms_px = 0 WHERE max_rms_px IS NULL")
    op.execute("UPDATE verifications SET verdict = 'fail' WHERE verdict = 'inconclusive'")
    with op.batch_alter_table("verifications") as batch:
        batch.alter_column("max_rms_px", existing_type=sa.Float, nullable=False)
        batch.alter_column(
            "verdict", existing_type=sa.String(16), type_=sa.String(8), existing_nullable=False
        )
