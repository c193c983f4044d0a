"""workers on other machines: which host runs a job (a restart interrupts only its own host's
dead workers' jobs); artefacts stored in the database, so workers and the server share them
without a shared disk

Revision ID: 0004
Revises: 0003
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("job") as batch:
        batch.add_column(sa.Column("worker_host", sa.String(255), nullable=True))
    op.create_table(
        "artifact",
        sa.Column("path", sa.String(255), primary_key=True),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("size", sa.BigInteger(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
    )


def downgrade() -> None:
    op.drop_table("artifact")
    with op.batch_alter_table("job") as batch:
        batch.drop_column("worker_host")
