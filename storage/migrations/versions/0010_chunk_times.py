"""A recording chunk keeps the time each of its samples was taken

Revision ID: 0010
Revises: 0009
"""

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("recording_chunk") as batch:
        batch.add_column(sa.Column("times", sa.LargeBinary(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("recording_chunk") as batch:
        batch.drop_column("times")
