"""Robot runs: generated trajectories played on a real robot, with where the hand ended.

Revision ID: 0008
Revises: 0007
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "robot_run",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("arm", sa.String(8), nullable=False),
        sa.Column("robot", sa.String(128), nullable=False),
        sa.Column("generator_id", sa.Integer(), sa.ForeignKey("model.id", ondelete="SET NULL"), nullable=True),
        sa.Column("selector_id", sa.Integer(), sa.ForeignKey("model.id", ondelete="SET NULL"), nullable=True),
        sa.Column("trajectory", sa.JSON(), nullable=False),
        sa.Column("duration_s", sa.Float(), nullable=False),
        sa.Column("safety", sa.JSON(), nullable=False),
        sa.Column("outcome", sa.String(16), nullable=False),
        sa.Column("final_joints", sa.JSON(), nullable=False),
        sa.Column("hand_end", sa.JSON(), nullable=False),
        sa.Column("mark", sa.JSON(), nullable=True),
        sa.Column("error_mm", sa.Float(), nullable=True),
        sa.Column("detail", sa.Text(), nullable=False),
        sa.Column("image", sa.String(255), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_robot_run_generator_id", "robot_run", ["generator_id"])


def downgrade() -> None:
    op.drop_table("robot_run")
