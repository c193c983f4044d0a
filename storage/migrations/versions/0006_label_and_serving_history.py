"""every change of a demo's labels kept (who, when, each field before and after), so a review can be
read back and undone; every change of what predict serves kept (which model, when, why), so it never
changes unsaid and a withdrawn acceptance goes back to the model that served before

Revision ID: 0006
Revises: 0005
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "label_change",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("demo_id", sa.Integer(), sa.ForeignKey("demo.id", ondelete="CASCADE"), nullable=False),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("by", sa.String(64), nullable=False),
        sa.Column("changes", sa.JSON(), nullable=False),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_label_change_demo_id", "label_change", ["demo_id"])
    op.create_table(
        "serving_change",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("model_id", sa.Integer(), sa.ForeignKey("model.id", ondelete="CASCADE"), nullable=False),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_serving_change_role", "serving_change", ["role"])


def downgrade() -> None:
    op.drop_index("ix_serving_change_role", "serving_change")
    op.drop_table("serving_change")
    op.drop_index("ix_label_change_demo_id", "label_change")
    op.drop_table("label_change")
