"""The study entry link: a key per study, its state and quota, completion and screen-out modes,
the seed policy and the idle limit; recruitment ids and further access tokens of sessions

Revision ID: 0010_entry
Revises: 0009_analysis
Create Date: 2026-12-16 05:45:00.000000

Every existing study gets its own random entry key here. Existing sessions get no idle limit
(NULL): they were made before one existed, and their status stays what it was.
"""

import secrets
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010_entry"
down_revision: str | None = "0009_analysis"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# Plain ALTER TABLE throughout, never batch mode: on SQLite a batch copies and drops the table,
# and dropping ``studies`` or ``participant_sessions`` cascades to their sessions and answers.
STUDY_COLUMNS = (
    sa.Column("entry_key", sa.String(length=32), nullable=False, server_default=""),
    sa.Column("entry_state", sa.String(length=16), nullable=False, server_default="open"),
    sa.Column("max_participants", sa.Integer(), nullable=True),
    sa.Column("count_inactive", sa.Boolean(), nullable=False, server_default=sa.true()),
    sa.Column("completion_code_mode", sa.String(length=16), nullable=False, server_default="random"),
    sa.Column("fixed_completion_code", sa.String(length=32), nullable=True),
    sa.Column("screenout_redirect_url", sa.String(length=2000), nullable=True),
    sa.Column("screenout_code", sa.String(length=32), nullable=True),
    sa.Column("seed_policy", sa.String(length=16), nullable=False, server_default="random"),
    sa.Column("seed_list", sa.JSON(), nullable=True),
    sa.Column("idle_limit_min", sa.Integer(), nullable=False, server_default="30"),
)
SESSION_COLUMNS = (
    sa.Column("platform", sa.String(length=16), nullable=True),
    sa.Column("platform_id", sa.String(length=200), nullable=True),
    sa.Column("idle_limit_s", sa.Integer(), nullable=True),
)


def upgrade() -> None:
    for column in STUDY_COLUMNS:
        op.add_column("studies", column)
    studies = sa.table("studies", sa.column("id", sa.Integer), sa.column("entry_key", sa.String))
    connection = op.get_bind()
    for (study_id,) in connection.execute(sa.select(studies.c.id)).all():
        key = secrets.token_urlsafe(16)
        connection.execute(studies.update().where(studies.c.id == study_id).values(entry_key=key))
    op.create_index("ix_studies_entry_key", "studies", ["entry_key"], unique=True)
    for column in SESSION_COLUMNS:
        op.add_column("participant_sessions", column)
    op.create_index(
        "ix_participant_sessions_platform_id",
        "participant_sessions",
        ["study_id", "platform", "platform_id"],
        unique=True,
    )
    op.create_table(
        "session_access_tokens",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("token_hash", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["session_id"], ["participant_sessions.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("token_hash"),
    )
    op.create_index("ix_session_access_tokens_session_id", "session_access_tokens", ["session_id"], unique=False)


def downgrade() -> None:
    op.drop_index("ix_session_access_tokens_session_id", table_name="session_access_tokens")
    op.drop_table("session_access_tokens")
    op.drop_index("ix_participant_sessions_platform_id", table_name="participant_sessions")
    for column in reversed(SESSION_COLUMNS):
        op.drop_column("participant_sessions", column.name)  # plain ALTER TABLE (SQLite >= 3.35)
    op.drop_index("ix_studies_entry_key", table_name="studies")
    for column in reversed(STUDY_COLUMNS):
        op.drop_column("studies", column.name)
