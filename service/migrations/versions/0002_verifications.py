"""Drift checks (verifications) and the version each profile version replaced.

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("profile_versions", sa.Column("previous_version", sa.Integer, nullable=True))
    op.create_table(
        "verifications",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column(
            "camera_id",
            sa.String(64),
            sa.ForeignKey("cameras.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("profile_version", sa.Integer, nullable=False),
        sa.Column("verdict", sa.String(8), nullable=False),
        sa.Column("rms", sa.Float, nullable=False),
        sa.Column("max_rms_px", sa.Float, nullable=False),
        sa.Column("input_kind", sa.String(16), nullable=False),
        sa.Column("result", sa.JSON, nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.create_index("ix_verifications_camera_id", "verifications", ["camera_id"])


def downgrade() -> None:
    op.drop_index("ix_verifications_camera_id", "verifications")
    op.drop_table("verifications")
    with op.batch_alter_table("profile_versions") as batch:
        batch.drop_column("previous_version")
