"""language of each study: the participant pages' language, 'en' for every existing study

Revision ID: 0008_language
Revises: 0007
Create Date: 2026-12-16 06:00:00.000000

Every study made before this revision showed its participants the English text, which the server
default fills in. A study's language is "en" or one with a catalogue in locales/ (app/languages.py).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008_language"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.add_column(sa.Column("language", sa.String(length=16), nullable=False, server_default="en"))


def downgrade() -> None:
    # a plain ALTER TABLE (SQLite >= 3.35): a batch rebuild of studies would cascade-delete its sessions
    op.drop_column("studies", "language")
