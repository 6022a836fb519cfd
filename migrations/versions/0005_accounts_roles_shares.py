"""dashboard sessions kept on the server, roles, study owners and shares, the refusal cap

Revision ID: 0005_security
Revises: 0004
Create Date: 2026-12-16 02:30:00.000000

Accounts that exist before this revision could do everything (there were no roles), so they
become admins: the upgrade takes nothing away from a running lab; an admin then narrows roles
(`jpal admin create-user --role`, docs/security-accounts.md). New accounts default to
'experimenter'. Existing studies get no owner (only admins see them until shared). Studies get
the default cap of 20 refused answers per question.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Only ADD COLUMN and CREATE INDEX on existing tables: on SQLite anything else makes batch mode
    # copy the table and drop the old one, and dropping studies would cascade to its sessions.
    with op.batch_alter_table("experimenters", schema=None) as batch_op:
        batch_op.add_column(sa.Column("role", sa.String(length=16), nullable=False, server_default="experimenter"))
        batch_op.add_column(sa.Column("disabled_at", sa.DateTime(timezone=True), nullable=True))
    op.execute(sa.text("UPDATE experimenters SET role = 'admin'"))  # they could do everything before
    op.add_column("studies", sa.Column("max_refusals_per_question", sa.Integer(), nullable=False, server_default="20"))
    if op.get_bind().dialect.name == "sqlite":  # SQLite adds a column with its reference in place
        if not _has_column("studies", "owner_id"):  # left by a downgrade (see there)
            op.execute(sa.text("ALTER TABLE studies ADD COLUMN owner_id INTEGER REFERENCES experimenters (id)"))
    else:
        op.add_column("studies", sa.Column("owner_id", sa.Integer(), nullable=True))
        op.create_foreign_key("fk_studies_owner_id_experimenters", "studies", "experimenters", ["owner_id"], ["id"])
    op.create_index(op.f("ix_studies_owner_id"), "studies", ["owner_id"], unique=False)
    op.create_table(
        "study_shares",
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["experimenter_id"], ["experimenters.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["study_id"], ["studies.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("study_id", "experimenter_id"),
    )
    op.create_index(op.f("ix_study_shares_experimenter_id"), "study_shares", ["experimenter_id"], unique=False)
    op.create_table(
        "dashboard_sessions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("id_hash", sa.String(length=64), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("last_seen_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["experimenter_id"], ["experimenters.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("id_hash"),
    )
    op.create_index(
        op.f("ix_dashboard_sessions_experimenter_id"), "dashboard_sessions", ["experimenter_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_dashboard_sessions_experimenter_id"), table_name="dashboard_sessions")
    op.drop_table("dashboard_sessions")
    op.drop_index(op.f("ix_study_shares_experimenter_id"), table_name="study_shares")
    op.drop_table("study_shares")
    op.drop_index(op.f("ix_studies_owner_id"), table_name="studies")
    if op.get_bind().dialect.name != "sqlite":
        op.drop_constraint("fk_studies_owner_id_experimenters", "studies", type_="foreignkey")
        op.drop_column("studies", "owner_id")
    # On SQLite the column stays: SQLite drops no column that holds a reference, and copying the
    # table instead would cascade-delete every participant session. It is nullable and unused by
    # the older schema; upgrading again reuses it.
    op.drop_column("studies", "max_refusals_per_question")
    with op.batch_alter_table("experimenters", schema=None) as batch_op:
        batch_op.drop_column("disabled_at")
        batch_op.drop_column("role")


def _has_column(table: str, column: str) -> bool:
    return column in {found["name"] for found in sa.inspect(op.get_bind()).get_columns(table)}
