"""studies: who may resume a session by its recruitment id, a per-client rate of session creation
at the entry link, an option to require a recruitment id and a start deadline; entry_creations:
the sessions made at the entry link per client (hashed), for that rate

Revision ID: 0014_studyday
Revises: 0013_divergence
Create Date: 2026-12-22 05:40:00.000000

Existing studies get the secure defaults (docs/prolific.md): a new browser resumes a session only
with the platform's per-submission value, at most 10 new sessions per client in 10 minutes, and a
session not started within 5 minutes frees its place in the quota.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0014_studyday"
down_revision: str | None = "0013_divergence"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # plain ADD COLUMN (as 0006): a batch rebuild of studies on SQLite would drop and re-create
    # the table, and its ON DELETE CASCADE would take every session with it
    op.add_column(
        "studies", sa.Column("resume_policy", sa.String(length=16), nullable=False, server_default="verified")
    )
    op.add_column("studies", sa.Column("entry_rate_limit", sa.Integer(), nullable=False, server_default="10"))
    op.add_column(
        "studies", sa.Column("require_recruitment_id", sa.Boolean(), nullable=False, server_default=sa.false())
    )
    op.add_column("studies", sa.Column("start_deadline_min", sa.Integer(), nullable=False, server_default="5"))
    op.create_table(
        "entry_creations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("client_hash", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["study_id"], ["studies.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_entry_creations_study_id", "entry_creations", ["study_id"])
    op.create_index("ix_entry_creations_client_hash", "entry_creations", ["client_hash"])


def downgrade() -> None:
    op.drop_index("ix_entry_creations_client_hash", table_name="entry_creations")
    op.drop_index("ix_entry_creations_study_id", table_name="entry_creations")
    op.drop_table("entry_creations")
    for column in ("start_deadline_min", "require_recruitment_id", "entry_rate_limit", "resume_policy"):
        op.drop_column("studies", column)  # plain ALTER TABLE (SQLite >= 3.35), as in upgrade
