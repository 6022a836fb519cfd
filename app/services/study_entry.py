"""The study entry link ``/join/{key}``: one URL for every recruit.

Each study has one unguessable key (128 random bits). An arrival at its link:

1. with a recruitment id (``app.services.recruitment``) the study has seen before resumes that
   session: it gets a further access token of its own (the session's first token is stored only
   as a hash, so it cannot be handed out again), or sees "already completed" with its code if
   the session is finished;
2. without an id, the entry cookie (the session's token, set on the first arrival, sent only to
   this study's entry link) resumes the session the browser had;
3. else a new session is made, unless the study is paused, closed or full: assigned to the
   study's algorithm with the fewest sessions that count (``balanced_assignment``), seeded by
   the study's seed policy, with the study's completion code mode and idle limit.

All of it happens in one transaction that locks the study's row (``app.db.locking``; on SQLite
every write transaction queues anyway), so that concurrent arrivals, in any number of server
processes, count the sessions one after the other: the quota is never exceeded, the balance
holds, and one recruitment id never gets two sessions (the unique index on the study, platform
and id backs that up).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from app.db import entry as db_entry
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, Study, utc_now
from app.errors import Invalid, NotFound
from app.services import completion, idle
from app.services.participant import new_session
from app.services.participant.creation import SessionPlan, transient_session
from app.services.participant.events import LogEvent, opening_event
from app.services.participant.live import new_agent
from app.services.participant.tokens import hash_token, new_token
from app.services.participant.transactions import transaction
from app.services.recruitment import Recruitment, recruitment_of
from app.services.studies import balanced_assignment
from app.services.study_sessions import plan_without_seed, session_plan

ENTRY_STATES = ("open", "paused", "closed")
MAX_ACCESS_TOKENS = 5  # further tokens kept per session: a sixth re-arrival retires the oldest
MAX_KEY_LENGTH = 64
_KEY_CHARACTERS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_")


class EntryNotFound(NotFound):
    """No study has this entry key."""


@dataclass(frozen=True)
class Arrival:
    """What an arrival at the entry link gets.

    ``kind`` is ``session`` (go to the session page of ``token``), ``completed`` (its session is
    finished: ``completion_code`` and the completion redirect) or ``unavailable`` (``reason``
    paused, closed or full, and the study's screen-out redirect)."""

    kind: str
    study_name: str
    language: str  # of the study's participant pages
    token: str | None = None
    created: bool = False
    reason: str | None = None
    completion_code: str | None = None
    redirect_url: str | None = None


def entry_url(base_url: str, key: str) -> str:
    return f"{base_url.rstrip('/')}/join/{key}"


def plausible_key(key: str) -> bool:
    """Whether ``key`` could be an entry key at all (the database is not asked otherwise)."""
    return 16 <= len(key) <= MAX_KEY_LENGTH and set(key) <= _KEY_CHARACTERS


def join(
    factory: sessionmaker[Session], key: str, query: Mapping[str, str], cookie_token: str | None = None
) -> Arrival:
    """Handle one arrival at ``/join/{key}`` (module docstring); ``EntryNotFound`` for a bad key."""
    if not plausible_key(key):
        raise EntryNotFound("no study has this entry link")
    recruit = recruitment_of(query)
    # First without the write lock: a finished session, or a cookie that already holds the
    # arrival's own session, needs no write at all.
    with transaction(factory, read_only=True) as db:
        study = db_entry.study_by_entry_key(db, key)
        if study is None:
            raise EntryNotFound("no study has this entry link")
        known = _known_session(db, study, recruit, cookie_token)
        quick = None if known is None else _resume_without_writing(db, study, known, cookie_token)
    if quick is not None:
        return quick
    _OPENINGS.warm(study)  # a fresh agent per algorithm is built here, not under the write lock
    # One writer per process at a time: the others wait here, in order, rather than polling
    # SQLite's busy timeout (or PostgreSQL's row lock) all at once.
    with _WRITERS, transaction(factory) as db:
        study = db_entry.study_by_entry_key(db, key, lock=True)
        if study is None:
            raise EntryNotFound("no study has this entry link")
        known = _known_session(db, study, recruit, cookie_token)  # read again: it may be new
        if known is not None:
            return _resume(db, study, known, cookie_token)
        if not study.count_inactive:
            idle.expire_idle_sessions(db, study.id)  # timed-out sessions free their places now
        counts = db_entry.counted_algorithm_counts(db, study.id, study.count_inactive)
        reason = _unavailable(study, sum(counts.values()))
        if reason is not None:
            redirect = completion.screenout_redirect(study, recruit.params)
            return Arrival("unavailable", study.name, study.language, reason=reason, redirect_url=redirect)
        return _new_arrival(db, study, recruit, counts)


_WRITERS = threading.Lock()


def _known_session(
    db: Session, study: Study, recruit: Recruitment, cookie_token: str | None
) -> ParticipantSession | None:
    if recruit.platform is not None and recruit.platform_id is not None:
        return db_entry.session_by_platform_id(db, study.id, recruit.platform, recruit.platform_id)
    if not cookie_token:
        return None
    found = stored_sessions.session_by_token_hash(db, hash_token(cookie_token))
    return found if found is not None and found.study_id == study.id else None


def _resume_without_writing(
    db: Session, study: Study, known: ParticipantSession, cookie_token: str | None
) -> Arrival | None:
    """ "Already completed", or the cookie's own token back; None if a new token is needed."""
    if known.status == "finished":
        redirect = completion.completion_redirect(study, known)
        return Arrival(
            "completed", study.name, study.language, completion_code=known.completion_code, redirect_url=redirect
        )
    if cookie_token:
        holder = stored_sessions.session_by_token_hash(db, hash_token(cookie_token))
        if holder is not None and holder.id == known.id:
            return Arrival("session", study.name, study.language, token=cookie_token)
    return None


def _resume(db: Session, study: Study, known: ParticipantSession, cookie_token: str | None) -> Arrival:
    quick = _resume_without_writing(db, study, known, cookie_token)
    if quick is not None:
        return quick
    token = new_token()
    db_entry.add_access_token(db, known.id, hash_token(token), MAX_ACCESS_TOKENS)
    return Arrival("session", study.name, study.language, token=token)


def _unavailable(study: Study, counted: int) -> str | None:
    if study.entry_state != "open":
        return study.entry_state
    if study.max_participants is not None and counted >= study.max_participants:
        return "full"
    return None


def _new_arrival(db: Session, study: Study, recruit: Recruitment, counts: Mapping[str, int]) -> Arrival:
    algorithm = balanced_assignment(study.algorithms, counts, 1)[0]
    plan = session_plan(db, study, algorithm)
    created = new_session(db, study, plan, _OPENINGS.get(plan))
    _OPENINGS.remember(plan, created.opening)
    row = created.row
    row.platform, row.platform_id = recruit.platform, recruit.platform_id
    row.url_params = recruit.params
    row.last_activity_at = utc_now()  # arrived: the idle limit runs from now
    db.flush()
    return Arrival("session", study.name, study.language, token=created.token, created=True)


class _Openings:
    """The opening log entry of a fresh agent per plan (see ``new_session``): it comes before
    any random draw, so building one agent per configuration serves every later arrival."""

    def __init__(self) -> None:
        self._entries: dict[tuple[object, ...], LogEvent] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _key(plan: SessionPlan) -> tuple[object, ...]:
        return (plan.config, plan.map_art)

    def get(self, plan: SessionPlan) -> LogEvent | None:
        return self._entries.get(self._key(plan))

    def warm(self, study: Study) -> None:
        """Build the opening of each of the study's algorithms not yet known (outside any
        transaction: building an agent takes a while, and the write lock must not wait on it)."""
        for algorithm in study.algorithms:
            plan = plan_without_seed(study, algorithm)
            if self.get(plan) is None:
                self.remember(plan, opening_event(new_agent(transient_session(plan))))

    def remember(self, plan: SessionPlan, opening: LogEvent) -> None:
        with self._lock:
            if len(self._entries) >= 64:
                self._entries.clear()
            self._entries.setdefault(self._key(plan), opening)


_OPENINGS = _Openings()


# ---- the experimenter's side ------------------------------------------------------------------


def set_entry_state(factory: sessionmaker[Session], study_id: int, state: str) -> str:
    """Open (reopen), pause or close the study's entry link; returns the new state."""
    if state not in ENTRY_STATES:
        raise Invalid(f"the entry link is one of {', '.join(ENTRY_STATES)}")
    with transaction(factory) as db:
        study = stored_sessions.study_by_id(db, study_id, lock=True)
        if study is None:
            raise NotFound(f"no study has id {study_id}")
        study.entry_state = state
    return state


def entry_link_of(factory: sessionmaker[Session], study_name: str, base_url: str) -> str:
    """The entry link of the study named ``study_name`` (created with the defaults if new)."""
    with transaction(factory) as db:
        study = stored_sessions.get_or_create_study(db, study_name)
        db.flush()
        return entry_url(base_url, study.entry_key)
