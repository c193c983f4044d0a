"""sample counts kept in columns; ids never reused on SQLite

Revision ID: 0002
Revises: 0001
"""

import json

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

ID_TABLES = ("demo", "recording", "target", "observation", "template", "job", "dataset", "model")


def upgrade() -> None:
    with op.batch_alter_table("demo") as batch:
        batch.add_column(sa.Column("sample_count", sa.Integer(), nullable=False, server_default="0"))
        batch.add_column(sa.Column("duration_s", sa.Double(), nullable=False, server_default="0"))
    with op.batch_alter_table("recording") as batch:
        batch.add_column(sa.Column("chunk_count", sa.Integer(), nullable=False, server_default="0"))
        batch.add_column(sa.Column("sample_count", sa.Integer(), nullable=False, server_default="0"))
    connection = op.get_bind()
    # Counts from the stored shapes (JSON "[T, 5]"), never from decoding the samples.
    for demo_id, shape, rate in connection.execute(sa.text("SELECT id, shape, rate_hz FROM demo")).all():
        count = json.loads(shape)[0]
        connection.execute(
            sa.text("UPDATE demo SET sample_count = :n, duration_s = :d WHERE id = :id"),
            {"n": count, "d": (count - 1) / rate, "id": demo_id},
        )
    chunks = connection.execute(sa.text("SELECT recording_id, shape FROM recording_chunk")).all()
    totals: dict[int, list[int]] = {}
    for recording_id, shape in chunks:
        total = totals.setdefault(recording_id, [0, 0])
        total[0] += 1
        total[1] += json.loads(shape)[0]
    for recording_id, (chunk_count, sample_count) in totals.items():
        connection.execute(
            sa.text("UPDATE recording SET chunk_count = :c, sample_count = :n WHERE id = :id"),
            {"c": chunk_count, "n": sample_count, "id": recording_id},
        )
    if connection.dialect.name == "sqlite":  # PostgreSQL's sequences never hand out an id twice
        for table in ID_TABLES:
            with op.batch_alter_table(table, recreate="always", table_kwargs={"sqlite_autoincrement": True}):
                pass


def downgrade() -> None:
    with op.batch_alter_table("recording") as batch:
        batch.drop_column("sample_count")
        batch.drop_column("chunk_count")
    with op.batch_alter_table("demo") as batch:
        batch.drop_column("duration_s")
        batch.drop_column("sample_count")
