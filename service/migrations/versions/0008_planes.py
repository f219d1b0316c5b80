"""Measurement planes: a camera's named planes, their pose and re-estimations (issue 25).

A plane (``POST /cameras/{id}/planes``) keeps its document (the pose and the view it
was estimated from), the profile version it was estimated with, and the history of
its re-estimations when another version became active.

Revision ID: 0008
Revises: 0007
"""

import sqlalchemy as sa
from alembic import op

from service.migrations.ops import TZ, owned_by

revision = "0008"
down_revision = "0007"


def upgrade() -> None:
    op.create_table(
        "planes",
        owned_by("camera_id", sa.String(64), "cameras.id", primary_key=True),
        sa.Column("name", sa.String(64), primary_key=True),
        sa.Column("document", sa.JSON, nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("options", sa.JSON, nullable=False),
        sa.Column("profile_version", sa.Integer, nullable=False),
        sa.Column("history", sa.JSON, nullable=False),
        sa.Column("failure", sa.Text, nullable=True),
        sa.Column("created_at", TZ, nullable=False),
        sa.Column("updated_at", TZ, nullable=False),
    )


def downgrade() -> None:
    op.drop_table("planes")
