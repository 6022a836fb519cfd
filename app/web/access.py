"""The dashboard's access checks (rules in app.services.accounts.access), for routes to call first.

A study or session the account may not read is answered 404, as one that does not exist (its
existence is not revealed); one it may read but not change is 403.
"""

from __future__ import annotations

from fastapi import HTTPException, Request

from app.db.models import Experimenter
from app.services import accounts
from app.services.accounts import Access
from app.web.deps import session_factory

READ_ONLY = "your role may only read this study"


def _checked(found: Access, what: str, change: bool) -> None:
    if found is Access.NONE:
        raise HTTPException(status_code=404, detail=f"no {what}")
    if change and found is not Access.CHANGE:
        raise HTTPException(status_code=403, detail=READ_ONLY)


def check_study(request: Request, experimenter: Experimenter, study_id: int, change: bool = False) -> None:
    """404 unless the account may read the study; 403 if ``change`` and it may only read it."""
    _checked(
        accounts.study_access(session_factory(request), experimenter, study_id), f"study has id {study_id}", change
    )


def check_session(request: Request, experimenter: Experimenter, session_id: int, change: bool = False) -> None:
    """As ``check_study``, for the study of a participant session."""
    found = accounts.session_access(session_factory(request), experimenter, session_id)
    _checked(found, f"session has id {session_id}", change)


def check_writer(experimenter: Experimenter) -> None:
    """403 for a viewer (creating studies, launching simulation runs)."""
    if not accounts.can_write(experimenter):
        raise HTTPException(status_code=403, detail="a viewer account cannot do this")


def check_admin(experimenter: Experimenter) -> None:
    if not accounts.is_admin(experimenter):
        raise HTTPException(status_code=403, detail="only an admin can do this")
