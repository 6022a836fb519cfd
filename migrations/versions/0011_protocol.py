"""The study protocol: each study's protocol configuration, the consent and questionnaire of
each session, its page visits, practice answers and questionnaire answers

Revision ID: 0011_protocol
Revises: 0010_entry
Create Date: 2026-12-16 06:00:00.000000

Every existing study gets no protocol (NULL: the default protocol, instructions then training
then the completion page, what studies did before this revision); existing sessions have no
consent, no questionnaire and no page visits.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011_protocol"
down_revision: str | None = "0010_entry"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

SESSION_FK = "participant_sessions.id"


def upgrade() -> None:
    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.add_column(sa.Column("protocol", sa.JSON(), nullable=True))
    with op.batch_alter_table("participant_sessions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("consent_choice", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("consent_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("questionnaire_at", sa.DateTime(timezone=True), nullable=True))
    op.create_table(
        "page_visits",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("page", sa.String(length=16), nullable=False),
        sa.Column("entered_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("left_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["session_id"], [SESSION_FK], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("session_id", "page"),
    )
    op.create_index(op.f("ix_page_visits_session_id"), "page_visits", ["session_id"], unique=False)
    op.create_table(
        "practice_answers",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("question", sa.Integer(), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=24), nullable=False),
        sa.Column("preference", sa.String(length=16), nullable=True),
        sa.Column("warning", sa.Boolean(), nullable=True),
        sa.Column("correct", sa.Boolean(), nullable=False),
        sa.Column("response_ms", sa.Integer(), nullable=False),
        sa.Column("received_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["session_id"], [SESSION_FK], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("session_id", "question", "attempt"),
    )
    op.create_index(op.f("ix_practice_answers_session_id"), "practice_answers", ["session_id"], unique=False)
    op.create_table(
        "questionnaire_answers",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("item_id", sa.String(length=40), nullable=False),
        sa.Column("item_type", sa.String(length=16), nullable=False),
        sa.Column("value_number", sa.Float(), nullable=True),
        sa.Column("value_text", sa.Text(), nullable=True),
        sa.Column("answered_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["session_id"], [SESSION_FK], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("session_id", "item_id"),
    )
    op.create_index(op.f("ix_questionnaire_answers_session_id"), "questionnaire_answers", ["session_id"], unique=False)


def downgrade() -> None:
    for table in ("questionnaire_answers", "practice_answers", "page_visits"):
        op.drop_index(op.f(f"ix_{table}_session_id"), table_name=table)
        op.drop_table(table)
    # Not in batch mode: on SQLite a batch would copy and drop the table, and dropping studies
    # (foreign keys on) would delete every session of it. SQLite (3.35 and later) drops a plain
    # column in place.
    for column in ("questionnaire_at", "consent_at", "consent_choice"):
        op.drop_column("participant_sessions", column)
    op.drop_column("studies", "protocol")
