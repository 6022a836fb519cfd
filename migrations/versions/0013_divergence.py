"""The machine signature of sessions and runs, and the record a rebuild checks its replay against

Revision ID: 0013_divergence
Revises: 0012_headroom
Create Date: 2026-12-22 05:30:00.000000

``machine`` (participant_sessions, simulation_runs): the signature (app.core.machine) of the
machine a session was created on or a run was computed on. ``query_digest`` (session_answers):
a digest of the question an answer was given to, so that a replay on another machine finds the
first answer whose question it does not reproduce. ``replay_skips`` (participant_sessions): the
stored answers a rebuild could not replay, as [[start, stop], ...]. Existing rows keep NULL:
their machine is unknown, and their answers are checked by kind only, as before.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013_divergence"
down_revision: str | None = "0012_headroom"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("participant_sessions") as batch:
        batch.add_column(sa.Column("machine", sa.String(length=200), nullable=True))
        batch.add_column(sa.Column("replay_skips", sa.JSON(), nullable=True))
    with op.batch_alter_table("simulation_runs") as batch:
        batch.add_column(sa.Column("machine", sa.String(length=200), nullable=True))
    with op.batch_alter_table("session_answers") as batch:
        batch.add_column(sa.Column("query_digest", sa.String(length=16), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("session_answers") as batch:
        batch.drop_column("query_digest")
    with op.batch_alter_table("simulation_runs") as batch:
        batch.drop_column("machine")
    with op.batch_alter_table("participant_sessions") as batch:
        batch.drop_column("replay_skips")
        batch.drop_column("machine")
