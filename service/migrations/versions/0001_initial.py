"""Initial schema: servers, cameras, profile versions, calibrations, inputs, blobs, detections.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

from service.migrations.ops import TZ, owned_by

revision = "0001"
down_revision = None


def upgrade() -> None:
    op.create_table(
        "servers",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("hostname", sa.String(255), nullable=False),
        sa.Column("pid", sa.Integer, nullable=False),
        sa.Column("started_at", TZ, nullable=False),
        sa.Column("heartbeat_at", TZ, nullable=False),
    )
    op.create_table(
        "cameras",
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("description", sa.Text, nullable=False),
        sa.Column("created_at", TZ, nullable=False),
        sa.Column("active_version", sa.Integer, nullable=True),
    )
    op.create_table(
        "profile_versions",
        owned_by("camera_id", sa.String(64), "cameras.id", primary_key=True),
        sa.Column("version", sa.Integer, primary_key=True),
        sa.Column("document", sa.Text, nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("source", sa.String(32), nullable=False),
        sa.Column("calibration_id", sa.String(32), nullable=True),
        sa.Column("created_at", TZ, nullable=False),
    )
    op.create_table(
        "calibrations",
        sa.Column("id", sa.String(32), primary_key=True),
        owned_by("camera_id", sa.String(64), "cameras.id", nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("options", sa.JSON, nullable=False),
        sa.Column("input_kind", sa.String(16), nullable=False),
        sa.Column("stage", sa.String(32), nullable=False),
        sa.Column("progress_done", sa.Integer, nullable=False),
        sa.Column("progress_total", sa.Integer, nullable=False),
        sa.Column("fraction", sa.Float, nullable=False),
        sa.Column("result", sa.JSON, nullable=True),
        sa.Column("error", sa.Text, nullable=True),
        sa.Column("profile_version", sa.Integer, nullable=True),
        sa.Column("server_id", sa.String(32), nullable=True),
        sa.Column("attempts", sa.Integer, nullable=False),
        sa.Column("created_at", TZ, nullable=False),
        sa.Column("updated_at", TZ, nullable=False),
    )
    op.create_index("ix_calibrations_camera_id", "calibrations", ["camera_id"])
    op.create_index("ix_calibrations_status", "calibrations", ["status"])
    op.create_table(
        "blobs",
        sa.Column("sha256", sa.String(64), primary_key=True),
        sa.Column("size", sa.Integer, nullable=False),
        sa.Column("data", sa.LargeBinary, nullable=False),
    )
    op.create_table(
        "calibration_inputs",
        owned_by("calibration_id", sa.String(32), "calibrations.id", primary_key=True),
        sa.Column("position", sa.Integer, primary_key=True),
        sa.Column("name", sa.String(255), nullable=False),
        sa.Column("sha256", sa.String(64), sa.ForeignKey("blobs.sha256"), nullable=False),
    )
    op.create_index("ix_calibration_inputs_sha256", "calibration_inputs", ["sha256"])
    op.create_table(
        "detections",
        owned_by("sha256", sa.String(64), "blobs.sha256", primary_key=True),
        sa.Column("pattern", sa.String(16), primary_key=True),
        sa.Column("result", sa.JSON, nullable=False),
    )


def downgrade() -> None:
    for table in (
        "detections",
        "calibration_inputs",
        "blobs",
        "calibrations",
        "profile_versions",
        "cameras",
        "servers",
    ):
        op.drop_table(table)
