"""study_quality_thresholds: the participant-quality thresholds an experimenter sets per study

Revision ID: 0009_analysis
Revises: 0008_language
Create Date: 2026-12-16 06:00:00.000000

One row per study whose experimenter changed the thresholds of app.services.data.quality (very fast
answers, the pause left out of active time, the flag's agreement and fast-share limits). Studies
stored before this revision have no row and keep the defaults they were analysed with.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009_analysis"
down_revision: str | None = "0008_language"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "study_quality_thresholds",
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("fast_ms", sa.Integer(), nullable=False),
        sa.Column("pause_ms", sa.Integer(), nullable=False),
        sa.Column("min_agreement", sa.Float(), nullable=False),
        sa.Column("max_fast_share", sa.Float(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["study_id"], ["studies.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("study_id"),
    )


def downgrade() -> None:
    op.drop_table("study_quality_thresholds")
