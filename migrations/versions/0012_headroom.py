"""agent_snapshots: the latest snapshot of each session's agent, so that a rebuild replays only
the answers after it

Revision ID: 0012_headroom
Revises: 0011_protocol
Create Date: 2026-12-16 06:00:00.000000

A snapshot is a cache of what the stored answers already determine (docs/architecture.md): a
session without one, or with one of another app version, is rebuilt from all its answers as
before, so existing rows need nothing.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0012_headroom"
down_revision: str | None = "0011_protocol"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "agent_snapshots",
        sa.Column("session_id", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("answers_count", sa.Integer(), nullable=False),
        sa.Column("app_version", sa.String(length=64), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["session_id"], ["participant_sessions.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("session_id"),
    )


def downgrade() -> None:
    op.drop_table("agent_snapshots")
