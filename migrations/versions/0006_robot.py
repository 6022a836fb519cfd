"""the robot in the loop: study options, a robot key per session, acknowledged robot commands

Revision ID: 0005_robot
Revises: 0004
Create Date: 2026-12-16 02:40:00.000000

Existing studies get the options' defaults (no waiting, 30 s timeout, the board shows the
position), so nothing changes for them.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Plain ALTER TABLE, not batch mode: on SQLite a batch would copy and drop ``studies``, and the
    # drop cascades (ON DELETE CASCADE) to every participant session.
    op.add_column("studies", sa.Column("robot_wait", sa.Boolean(), nullable=False, server_default=sa.false()))
    op.add_column("studies", sa.Column("robot_timeout_s", sa.Integer(), nullable=False, server_default="30"))
    op.add_column("studies", sa.Column("robot_shows_position", sa.Boolean(), nullable=False, server_default=sa.false()))
    op.create_table(
        "robot_links",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("key_hash", sa.String(length=64), nullable=False),
        sa.Column("connected", sa.Boolean(), nullable=False),
        sa.Column("seen_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["session_id"], ["participant_sessions.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("key_hash"),
    )
    with op.batch_alter_table("robot_links", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_robot_links_session_id"), ["session_id"], unique=True)
    op.create_table(
        "robot_acks",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("command", sa.String(length=16), nullable=False),
        sa.Column("robot_ms", sa.Integer(), nullable=True),
        sa.Column("reported_ms", sa.Integer(), nullable=True),
        sa.Column("acked_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["session_id"], ["participant_sessions.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("session_id", "seq"),
    )
    with op.batch_alter_table("robot_acks", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_robot_acks_session_id"), ["session_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("robot_acks", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_robot_acks_session_id"))
    op.drop_table("robot_acks")
    with op.batch_alter_table("robot_links", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_robot_links_session_id"))
    op.drop_table("robot_links")
    for column in ("robot_shows_position", "robot_timeout_s", "robot_wait"):
        op.drop_column("studies", column)  # plain ALTER TABLE (SQLite >= 3.35), as in upgrade
