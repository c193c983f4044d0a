"""a user's decision on a model (accepted / rejected, with a note): what predict serves; segments
the segmenter proposes for a demo, kept apart from the user's own until accepted; a demo's content
hash, to find the same motion imported twice; its suspicion score, to find the odd ones out; a non-destructive trim

Revision ID: 0003
Revises: 0002
"""

import hashlib

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("demo") as batch:
        batch.add_column(sa.Column("proposed_segments", sa.JSON(), nullable=False, server_default="[]"))
        batch.add_column(sa.Column("content_sha256", sa.String(64), nullable=False, server_default=""))
        batch.add_column(sa.Column("suspicion", sa.Double(), nullable=False, server_default="0"))
        batch.add_column(sa.Column("suspicion_reasons", sa.JSON(), nullable=False, server_default="[]"))
        batch.create_index("ix_demo_suspicion", ["suspicion"])
        batch.add_column(sa.Column("trim_start_s", sa.Double(), nullable=True))
        batch.add_column(sa.Column("trim_end_s", sa.Double(), nullable=True))
        batch.create_index("ix_demo_content_sha256", ["content_sha256"])
    connection = op.get_bind()
    rows = connection.execute(sa.text("SELECT id, arm, rate_hz, data FROM demo")).all()
    for demo_id, arm, rate, data in rows:
        digest = hashlib.sha256(f"{arm}|{float(rate)!r}|".encode() + bytes(data)).hexdigest()
        connection.execute(sa.text("UPDATE demo SET content_sha256 = :h WHERE id = :id"), {"h": digest, "id": demo_id})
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
        batch.drop_column("trim_end_s")
        batch.drop_column("trim_start_s")
        batch.drop_index("ix_demo_suspicion")
        batch.drop_column("suspicion_reasons")
        batch.drop_column("suspicion")
        batch.drop_index("ix_demo_content_sha256")
        batch.drop_column("content_sha256")
        batch.drop_column("proposed_segments")
