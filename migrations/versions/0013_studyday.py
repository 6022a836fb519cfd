"""studies: who may resume a session by its recruitment id, a per-client rate of session creation
at the entry link, an option to require a recruitment id and a start deadline; entry_creations:
the sessions made at the entry link per client (hashed), for that rate

Revision ID: 0013_studyday
Revises: 0012_headroom
Create Date: 2026-12-22 05:40:00.000000

Existing studies get the secure defaults (docs/prolific.md): a new browser resumes a session only
with the platform's per-submission value, at most 10 new sessions per client in 10 minutes, and a
session not started within 5 minutes frees its place in the quota.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013_studyday"
down_revision: str | None = "0012_headroom"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("studies") as batch:
        batch.add_column(sa.Column("resume_policy", sa.String(length=16), server_default="verified", nullable=False))
        batch.add_column(sa.Column("entry_rate_limit", sa.Integer(), server_default="10", nullable=False))
        batch.add_column(
            sa.Column("require_recruitment_id", sa.Boolean(), server_default=sa.false(), nullable=False)
        )
        batch.add_column(sa.Column("start_deadline_min", sa.Integer(), server_default="5", nullable=False))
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
    with op.batch_alter_table("studies") as batch:
        batch.drop_column("start_deadline_min")
        batch.drop_column("require_recruitment_id")
        batch.drop_column("entry_rate_limit")
        batch.drop_column("resume_policy")
