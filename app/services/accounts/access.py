"""Who may do what on the dashboard: roles, study owners and share lists.

- ``admin``: accounts and every study (change and read).
- ``experimenter``: creates studies (it owns them); changes and reads its own studies and those
  shared with it; launches simulation runs.
- ``viewer``: reads (monitor, replay, analysis, exports) the studies shared with it; changes nothing.

A study without an owner (made by `jpal link`, `jpal serve --demo` or before owners existed) is
seen by admins only until it is shared. Stored simulation runs are the lab's, not a study's:
every role reads them. Exports of every study at once are for admins.
"""

from __future__ import annotations

from enum import Enum

from sqlalchemy.orm import Session, sessionmaker

from app.db import access as queries
from app.db import accounts as account_queries
from app.db.models import Experimenter, Study


class Access(Enum):
    NONE = "none"
    READ = "read"
    CHANGE = "change"


class AccessError(LookupError):
    """A share that cannot be made as asked (unknown account or study)."""


class UnknownAccount(AccessError):
    """No account has the name: said to the operator (`jpal admin share-study`), never on the
    dashboard's form, whose answer must not tell a study owner which accounts exist."""


def is_admin(experimenter: Experimenter) -> bool:
    return experimenter.role == "admin"


def can_write(experimenter: Experimenter) -> bool:
    """May create studies and launch simulation runs (not a viewer)."""
    return experimenter.role in ("admin", "experimenter")


def may_share(experimenter: Experimenter, study: Study) -> bool:
    """Whether the account may change the study's share list: its owner or an admin."""
    return is_admin(experimenter) or (experimenter.role == "experimenter" and study.owner_id == experimenter.id)


def study_access(factory: sessionmaker[Session], experimenter: Experimenter, study_id: int) -> Access:
    """What the account may do with the study (NONE also for a study that does not exist)."""
    with factory() as db:
        found = queries.owner_and_shared(db, study_id, experimenter.id)
    if found is None:
        return Access.NONE
    if is_admin(experimenter):
        return Access.CHANGE
    owned, shared = found
    if not (owned or shared):
        return Access.NONE
    return Access.CHANGE if experimenter.role == "experimenter" else Access.READ


def session_access(factory: sessionmaker[Session], experimenter: Experimenter, session_id: int) -> Access:
    """The account's access to a participant session: its study's."""
    with factory() as db:
        study_id = queries.study_of_session(db, session_id)
    return Access.NONE if study_id is None else study_access(factory, experimenter, study_id)


def visible_study_ids(factory: sessionmaker[Session], experimenter: Experimenter) -> set[int] | None:
    """The studies the account may read; None: every study (an admin)."""
    if is_admin(experimenter):
        return None
    with factory() as db:
        return queries.visible_study_ids(db, experimenter.id)


def share(factory: sessionmaker[Session], study_id: int, username: str, shared: bool = True) -> None:
    """Share the study with ``username`` (or stop sharing it)."""
    with factory() as db, db.begin():
        account = account_queries.experimenter_by_username(db, username)
        if account is None:
            raise UnknownAccount(f"no account named {username!r}")
        if queries.owner_and_shared(db, study_id, account.id) is None:
            raise AccessError(f"no study has id {study_id}")
        if shared:
            queries.add_share(db, study_id, account.id)
        else:
            queries.remove_share(db, study_id, account.id)


def shared_with(factory: sessionmaker[Session], study_id: int) -> list[str]:
    with factory() as db:
        return queries.shared_names(db, study_id)
