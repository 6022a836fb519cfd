"""The transactions of the participant session's code."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy.orm import Session, sessionmaker

from app.db.engine import READ_ONLY


@contextmanager
def transaction(factory: sessionmaker[Session], read_only: bool = False) -> Iterator[Session]:
    """A transaction; read-only ones do not take SQLite's write lock (see app.db.engine)."""
    with factory() as db, db.begin():
        if read_only:
            db.connection(execution_options={READ_ONLY: True})
        yield db
