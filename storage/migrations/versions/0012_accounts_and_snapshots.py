"""Accounts, their API tokens and browser sessions; who made each demo, recording, target, job,
model, decision, calibration and robot run; dataset snapshots (what a training learned from) and
the samples of deleted demos a snapshot still names

Revision ID: 0012
Revises: 0011
"""

import sqlalchemy as sa
from alembic import op

revision = "0012"
down_revision = "0011"
branch_labels = None
depends_on = None

ATTRIBUTED = ("demo", "recording", "target", "job", "model", "calibration", "robot_run")


def upgrade() -> None:
    op.create_table(
        "account",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("name", sa.String(64), nullable=False, unique=True),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("password_hash", sa.String(255), nullable=False),
        sa.Column("disabled", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("created_by", sa.String(64), nullable=False),
        sqlite_autoincrement=True,
    )
    op.create_table(
        "api_token",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("account_id", sa.Integer(), sa.ForeignKey("account.id", ondelete="CASCADE"), nullable=False),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("secret_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("last_used_at", sa.DateTime(), nullable=True),
        sa.Column("revoked_at", sa.DateTime(), nullable=True),
        sa.Column("expires_at", sa.DateTime(), nullable=True),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_api_token_account_id", "api_token", ["account_id"])
    op.create_table(
        "login_session",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("account_id", sa.Integer(), sa.ForeignKey("account.id", ondelete="CASCADE"), nullable=False),
        sa.Column("secret_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("csrf", sa.String(64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("last_seen_at", sa.DateTime(), nullable=False),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_login_session_account_id", "login_session", ["account_id"])
    op.create_table(
        "dataset_snapshot",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("arms", sa.JSON(), nullable=False),
        sa.Column("content", sa.JSON(), nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("created_by", sa.String(64), nullable=False),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_dataset_snapshot_sha256", "dataset_snapshot", ["sha256"])
    op.create_table(
        "kept_samples",
        sa.Column("demo_id", sa.Integer(), primary_key=True, autoincrement=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("shape", sa.String(64), nullable=False),
    )
    for table in ATTRIBUTED:
        with op.batch_alter_table(table) as batch:
            batch.add_column(sa.Column("created_by", sa.String(64), nullable=False, server_default=""))
    op.create_index("ix_demo_created_by", "demo", ["created_by"])
    with op.batch_alter_table("model") as batch:
        batch.add_column(sa.Column("decided_by", sa.String(64), nullable=False, server_default=""))
        batch.add_column(sa.Column("snapshot_id", sa.Integer(), nullable=True))
        batch.create_foreign_key("fk_model_snapshot", "dataset_snapshot", ["snapshot_id"], ["id"], ondelete="SET NULL")
    with op.batch_alter_table("job") as batch:
        batch.add_column(sa.Column("snapshot_id", sa.Integer(), nullable=True))
        batch.create_foreign_key("fk_job_snapshot", "dataset_snapshot", ["snapshot_id"], ["id"], ondelete="SET NULL")
    with op.batch_alter_table("serving_change") as batch:
        batch.add_column(sa.Column("by", sa.String(64), nullable=False, server_default=""))


def downgrade() -> None:
    with op.batch_alter_table("serving_change") as batch:
        batch.drop_column("by")
    with op.batch_alter_table("job") as batch:
        batch.drop_constraint("fk_job_snapshot", type_="foreignkey")
        batch.drop_column("snapshot_id")
    with op.batch_alter_table("model") as batch:
        batch.drop_constraint("fk_model_snapshot", type_="foreignkey")
        batch.drop_column("snapshot_id")
        batch.drop_column("decided_by")
    op.drop_index("ix_demo_created_by", "demo")
    for table in ATTRIBUTED:
        with op.batch_alter_table(table) as batch:
            batch.drop_column("created_by")
    op.drop_table("kept_samples")
    op.drop_index("ix_dataset_snapshot_sha256", "dataset_snapshot")
    op.drop_table("dataset_snapshot")
    op.drop_index("ix_login_session_account_id", "login_session")
    op.drop_table("login_session")
    op.drop_index("ix_api_token_account_id", "api_token")
    op.drop_table("api_token")
    op.drop_table("account")
