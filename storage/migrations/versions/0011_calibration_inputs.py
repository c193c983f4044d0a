"""A calibration keeps a fingerprint of the targets and observations it was fitted from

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


def downgrade() -> None:
    with op.batch_alter_table("calibration") as batch:
        batch.drop_column("inputs_sha256")
