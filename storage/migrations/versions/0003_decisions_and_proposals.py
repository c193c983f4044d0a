"""a user's decision on a model (accepted / rejected, with a note): what predict serves; segments
the segmenter proposes for a demo, kept apart from the user's own until accepted

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("demo") as batch:
        batch.add_column(sa.Column("proposed_segments", sa.JSON(), nullable=False, server_default="[]"))
    with op.batch_alter_table("model") as batch:
        batch.add_column(sa.Column("decision", sa.String(16), nullable=True))
        batch.add_column(sa.Column("decision_note", sa.Text(), nullable=False, server_default=""))
        batch.add_column(sa.Column("decided_at", sa.DateTime(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("model") as batch:
        batch.drop_column("decided_at")
        batch.drop_column("decision_note")
        batch.drop_column("decision")
    with op.batch_alter_table("demo") as batch:
        batch.drop_column("proposed_segments")
