"""A demo's samples in a table of their own, so that listing demos never reads them

Revision ID: 0009
Revises: 0008
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "demo_samples",
        sa.Column("demo_id", sa.Integer(), sa.ForeignKey("demo.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("shape", sa.String(64), nullable=False),
    )
    op.execute("INSERT INTO demo_samples (demo_id, data, shape) SELECT id, data, shape FROM demo")
    with op.batch_alter_table("demo", table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.drop_column("data")
        batch.drop_column("shape")


def downgrade() -> None:
    with op.batch_alter_table("demo", table_kwargs={"sqlite_autoincrement": True}) as batch:
        batch.add_column(sa.Column("data", sa.LargeBinary(), nullable=False, server_default=""))
        batch.add_column(sa.Column("shape", sa.String(64), nullable=False, server_default="[0, 5]"))
    op.execute(
        "UPDATE demo SET data = (SELECT data FROM demo_samples WHERE demo_id = demo.id), "
        "shape = (SELECT shape FROM demo_samples WHERE demo_id = demo.id)"
    )
    op.drop_table("demo_samples")
