"""Drift checks (verifications) and the version each profile version replaced.

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

from service.migrations.ops import TZ, drop_columns, owned_by

revision = "0002"
down_revision = "0001"


def upgrade() -> None:
    op.add_column("profile_versions", sa.Column("previous_version", sa.Integer, nullable=True))
    op.create_table(
        "verifications",
        sa.Column("id", sa.String(32), primary_key=True),
        owned_by("camera_id", sa.String(64), "cameras.id", nullable=False),
        sa.Column("profile_version", sa.Integer, nullable=False),
        sa.Column("verdict", sa.String(8), nullable=False),
        sa.Column("rms", sa.Float, nullable=False),
        sa.Column("max_rms_px", sa.Float, nullable=False),
        sa.Column("input_kind", sa.String(16), nullable=False),
        sa.Column("result", sa.JSON, nullable=False),
        sa.Column("created_at", TZ, nullable=False),
    )
    op.create_index("ix_verifications_camera_id", "verifications", ["camera_id"])


def downgrade() -> None:
    op.drop_index("ix_verifications_camera_id", "verifications")
    op.drop_table("verifications")
    drop_columns("profile_versions", "previous_version")
