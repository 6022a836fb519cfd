"""Row locks for writers that read a row, check it and then change it.

On SQLite every write transaction already holds the database's write lock (BEGIN IMMEDIATE, see
``app.db.engine``), so such writers run one after the other. PostgreSQL runs them concurrently:
without a lock, two of them read the same row, both decide, and the later commit silently undoes
the earlier one (an abandoned session reopened by an answer, two answers numbered alike). Reading
the row ``FOR NO KEY UPDATE`` makes the second writer wait for the first to commit and then read
what it wrote. SQLite's dialect leaves the clause out.
"""

from __future__ import annotations

from typing import Any, TypeVar

from sqlalchemy import Select

SelectT = TypeVar("SelectT", bound=Select[Any])


def for_writer(query: SelectT, lock: bool) -> SelectT:
    """``query`` unchanged, or locking the rows it reads until the transaction ends (and reloading
    objects the ORM session holds already, so the checks see the committed values)."""
    if not lock:
        return query
    return query.with_for_update(key_share=True).execution_options(populate_existing=True)
