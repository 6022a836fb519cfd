"""atfq_state of each study, participant session and simulation run: 'recorded' for every row

Revision ID: 0005_fidelity
Revises: 0004
Create Date: 2026-12-16 02:30:00.000000

Which cell an after-the-fact query is about: 'recorded' (the clip's own cell, the paper's
algorithm and the only behaviour before this revision) or 'current' (the agent's cell when the
query is asked, as the published code does). Replay must use the mode a session was played with;
every row stored before this revision was played with 'recorded', which the server default fills in.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


TABLES = ("studies", "participant_sessions", "simulation_runs")


def upgrade() -> None:
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(
                sa.Column("atfq_state", sa.String(length=16), nullable=False, server_default="recorded")
            )


def downgrade() -> None:
    for table in TABLES:
        # a plain ALTER TABLE (SQLite >= 3.35): a batch rebuild of studies would cascade-delete
        # its sessions
        op.drop_column(table, "atfq_state")
