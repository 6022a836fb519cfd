"""numerics of each participant session and simulation run: 'exact' for the rows stored before

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 01:15:00.000000

A session is rebuilt by replaying its answers, which only reproduces the live agent with the
numerics it was played with. Sessions stored before this revision were played with the exact
(first release) numerics, so they are filled with 'exact'; new rows default to 'fast'. Stored
simulation runs get the same column, so a run's results say how they were computed.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


TABLES = ("participant_sessions", "simulation_runs")


def upgrade() -> None:
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.add_column(sa.Column("numerics", sa.String(length=16), nullable=False, server_default="exact"))
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.alter_column("numerics", server_default="fast", existing_type=sa.String(length=16))


def downgrade() -> None:
    for table in TABLES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_column("numerics")
