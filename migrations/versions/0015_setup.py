"""study_changes: every change of a study's options after its creation, with who and when;
participant_sessions.preview: the experimenter's preview sessions, kept out of the data

Revision ID: 0015_setup
Revises: 0014_studyday
Create Date: 2026-12-22 05:30:00.000000

Existing sessions are participants' (preview false); existing studies have no changes logged.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0015_setup"
down_revision: str | None = "0014_studyday"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "study_changes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("changed_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=True),
        sa.Column("username", sa.String(length=100), nullable=False),
        sa.Column("field", sa.String(length=40), nullable=False),
        sa.Column("old", sa.Text(), nullable=False),
        sa.Column("new", sa.Text(), nullable=False),
        sa.Column("launched", sa.Boolean(), nullable=False),
        sa.ForeignKeyConstraint(["study_id"], ["studies.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["experimenter_id"], ["experimenters.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_study_changes_study_id", "study_changes", ["study_id"])
    # Plain ADD COLUMN, not a batch: SQLite's batch mode would rebuild participant_sessions, and
    # dropping the old table (foreign keys on, as the app's engine has them) cascaded to every
    # session's answers (tests/db/test_migrations.py).
    op.add_column("participant_sessions", sa.Column("preview", sa.Boolean(), server_default=sa.false(), nullable=False))
    op.create_index("ix_participant_sessions_preview", "participant_sessions", ["preview"])


def downgrade() -> None:
    op.drop_index("ix_participant_sessions_preview", table_name="participant_sessions")
    op.drop_column("participant_sessions", "preview")
    op.drop_index("ix_study_changes_study_id", table_name="study_changes")
    op.drop_table("study_changes")
