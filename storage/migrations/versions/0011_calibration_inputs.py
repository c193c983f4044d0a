"""A calibration keeps a fingerprint of what it was fitted from; a robot run keeps the mark as
the camera saw it for the plan and after the motion, the robot's condition and the events during
the motion; a recording keeps the robot's condition as it began

Revision ID: 0011
Revises: 0010
"""

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("calibration") as batch:
        batch.add_column(sa.Column("inputs_sha256", sa.String(64), nullable=True))
    with op.batch_alter_table("robot_run") as batch:
        batch.add_column(sa.Column("seen_before", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("seen_after", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("condition", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("events", sa.JSON(), nullable=False, server_default="[]"))
        batch.add_column(sa.Column("correction_demo_id", sa.Integer(), nullable=True))
        batch.create_foreign_key(
            "fk_robot_run_correction_demo", "demo", ["correction_demo_id"], ["id"], ondelete="SET NULL"
        )
    with op.batch_alter_table("recording") as batch:
        batch.add_column(sa.Column("condition", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("correcting", sa.Integer(), nullable=True))
        batch.create_foreign_key("fk_recording_correcting", "robot_run", ["correcting"], ["id"], ondelete="SET NULL")


def downgrade() -> None:
    with op.batch_alter_table("recording") as batch:
        batch.drop_constraint("fk_recording_correcting", type_="foreignkey")
        batch.drop_column("correcting")
        batch.drop_column("condition")
    with op.batch_alter_table("robot_run") as batch:
        batch.drop_constraint("fk_robot_run_correction_demo", type_="foreignkey")
        batch.drop_column("correction_demo_id")
        batch.drop_column("events")
        batch.drop_column("condition")
        batch.drop_column("seen_after")
        batch.drop_column("seen_before")
    with op.batch_alter_table("calibration") as batch:
        batch.drop_column("inputs_sha256")
