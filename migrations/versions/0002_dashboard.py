"""dashboard: experimenters, study design, simulation runs

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 22:27:57.378964
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "experimenters",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("username", sa.String(length=100), nullable=False),
        sa.Column("password_hash", sa.String(length=255), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_login_at", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("username"),
    )
    op.create_table(
        "simulation_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("label", sa.String(length=200), nullable=False),
        sa.Column("algorithm", sa.String(length=16), nullable=False),
        sa.Column("setting", sa.String(length=16), nullable=False),
        sa.Column("p_btfq", sa.Float(), nullable=False),
        sa.Column("p_rec", sa.Float(), nullable=False),
        sa.Column("p_atfq", sa.Float(), nullable=False),
        sa.Column("trials", sa.Integer(), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("trials_done", sa.Integer(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("seconds", sa.Float(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_table(
        "simulation_trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("trial_index", sa.Integer(), nullable=False),
        sa.Column("optimal_found", sa.Boolean(), nullable=False),
        sa.Column("counters", sa.JSON(), nullable=False),
        sa.Column("seconds", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["simulation_runs.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("run_id", "trial_index"),
    )
    with op.batch_alter_table("simulation_trials", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_simulation_trials_run_id"), ["run_id"], unique=False)

    with op.batch_alter_table("participant_sessions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("excluded", sa.Boolean(), nullable=False, server_default=sa.false()))
        batch_op.add_column(sa.Column("url_params", sa.JSON(), nullable=False, server_default="{}"))

    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.add_column(sa.Column("algorithms", sa.JSON(), nullable=False, server_default='["jpal-ha"]'))
        batch_op.add_column(sa.Column("setting", sa.String(length=16), nullable=False, server_default="conservative"))
        batch_op.add_column(sa.Column("p_btfq", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("p_rec", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("p_atfq", sa.Float(), nullable=True))
        batch_op.add_column(sa.Column("map_art", sa.Text(), nullable=True))
        batch_op.add_column(sa.Column("completion_redirect_url", sa.String(length=2000), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.drop_column("completion_redirect_url")
        batch_op.drop_column("map_art")
        batch_op.drop_column("p_atfq")
        batch_op.drop_column("p_rec")
        batch_op.drop_column("p_btfq")
        batch_op.drop_column("setting")
        batch_op.drop_column("algorithms")

    with op.batch_alter_table("participant_sessions", schema=None) as batch_op:
        batch_op.drop_column("url_params")
        batch_op.drop_column("excluded")

    with op.batch_alter_table("simulation_trials", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_simulation_trials_run_id"))

    op.drop_table("simulation_trials")
    op.drop_table("simulation_runs")
    op.drop_table("experimenters")
