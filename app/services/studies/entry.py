"""The study entry link ``/join/{key}``: one URL for every recruit.

Each study has one unguessable key (128 random bits). An arrival at its link:

1. whose entry cookie holds a session of the study (the session's token, set on the first
   arrival, sent only to this study's entry link) resumes that session, whatever id it names
   (the same id, or none);
2. with a recruitment id (``app.services.studies.recruitment``) the study has seen before resumes that
   session only as the study's resume policy allows (``app.services.studies.entry_guard``: by default
   with the platform's matching per-submission value); it then gets a further access token of
   its own (the session's first token is stored only as a hash, so it cannot be handed out
   again; earlier tokens stay valid, so an open tab keeps working), or "already completed" with
   its code once the session has nothing left to do. Anyone else gets ``elsewhere``: return in
   the browser you started in, or contact the researcher;
3. else a new session is made, unless the study is paused, closed or full, the study requires a
   recruitment id and there is none (``no_id``), or the client has made as many sessions as the
   study's rate allows (``busy``): assigned to the study's algorithm with the fewest sessions
   that count (``balanced_assignment``; sessions not started within the study's start deadline
   do not count), seeded by the study's seed policy, with the study's completion code mode and
   idle limit.

A finished session whose questionnaire is still due resumes at its session page (the
questionnaire), not at "already completed": the code comes after the last required page.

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
from app.services.participant import idle, new_session
from app.services.participant.creation import SessionPlan, transient_session
from app.services.participant.events import LogEvent, opening_event
from app.services.participant.live import new_agent
from app.services.participant.protocol.spec import protocol_of
from app.services.participant.tokens import hash_token, new_token
from app.services.participant.transactions import transaction
from app.services.studies import completion, entry_guard
from app.services.studies.catalogue import balanced_assignment
from app.services.studies.recruitment import Recruitment, recruitment_of
from app.services.studies.sessions import plan_without_seed, session_plan

ENTRY_STATES = ("open", "paused", "closed")
MAX_KEY_LENGTH = 64
_KEY_CHARACTERS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_")


class EntryNotFound(NotFound):
    """No study has this entry key."""


@dataclass(frozen=True)
class Arrival:
    """What an arrival at the entry link gets.

    ``kind`` is ``session`` (go to the session page of ``token``), ``completed`` (its session is
    finished: ``completion_code`` and the completion redirect), ``elsewhere`` (a known id from a
    browser that may not resume it), ``no_id`` (the study needs a recruitment id), ``busy`` (the
    client's rate of new sessions is used up: ``retry_after`` seconds) or ``unavailable``
    (``reason`` paused, closed or full, and the study's screen-out redirect)."""

    kind: str
    study_name: str
    language: str  # of the study's participant pages
    token: str | None = None
    created: bool = False
    reason: str | None = None
    completion_code: str | None = None
    redirect_url: str | None = None
    retry_after: int | None = None


def entry_url(base_url: str, key: str) -> str:
    return f"{base_url.rstrip('/')}/join/{key}"


def plausible_key(key: str) -> bool:
    """Whether ``key`` could be an entry key at all (the database is not asked otherwise)."""
    return 16 <= len(key) <= MAX_KEY_LENGTH and set(key) <= _KEY_CHARACTERS


def join(
    factory: sessionmaker[Session],
    key: str,
    query: Mapping[str, str],
    cookie_token: str | None = None,
    client: str | None = None,
) -> Arrival:
    """Handle one arrival at ``/join/{key}`` (module docstring); ``EntryNotFound`` for a bad key.
    ``client`` is the client's address, for the rate of new sessions (None: not limited)."""
    if not plausible_key(key):
        raise EntryNotFound("no study has this entry link")
    recruit = recruitment_of(query)
    # First without the write lock: a finished session, a refused one, or a cookie that already
    # holds the arrival's own session, needs no write at all.
    with transaction(factory, read_only=True) as db:
        study = db_entry.study_by_entry_key(db, key)
        if study is None:
            raise EntryNotFound("no study has this entry link")
        known = _known_session(db, study, recruit, cookie_token)
        quick = None if known is None else _resume_without_writing(db, study, known, recruit, cookie_token)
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
            return _resume(db, study, known, recruit, cookie_token)
        return _create(db, study, recruit, client)


_WRITERS = threading.Lock()


def _create(db: Session, study: Study, recruit: Recruitment, client: str | None) -> Arrival:
    """A new session, or why there is none (under the study's write lock)."""
    if study.require_recruitment_id and recruit.platform_id is None and study.entry_state == "open":
        return Arrival("no_id", study.name, study.language)
    if not study.count_inactive:
        idle.expire_idle_sessions(db, study.id)  # timed-out sessions free their places now
    now = utc_now()
    counts = db_entry.counted_algorithm_counts(
        db, study.id, study.count_inactive, entry_guard.not_started_before(study, now)
    )
    reason = _unavailable(study, sum(counts.values()))
    if reason is not None:
        redirect = completion.screenout_redirect(study, recruit.params)
        return Arrival("unavailable", study.name, study.language, reason=reason, redirect_url=redirect)
    wait = entry_guard.creation_wait(db, study, client, now)
    if wait is not None:
        return Arrival("busy", study.name, study.language, retry_after=wait)
    entry_guard.count_creation(db, study, client, now)
    return _new_arrival(db, study, recruit, counts)


def _known_session(
    db: Session, study: Study, recruit: Recruitment, cookie_token: str | None
) -> ParticipantSession | None:
    """The cookie's session of this study if it names no other id; else the id's session."""
    held = _cookie_session(db, study, cookie_token)
    if held is not None and (recruit.platform_id is None or _same_id(held, recruit)):
        return held
    if recruit.platform is not None and recruit.platform_id is not None:
        return db_entry.session_by_platform_id(db, study.id, recruit.platform, recruit.platform_id)
    return None


def _cookie_session(db: Session, study: Study, cookie_token: str | None) -> ParticipantSession | None:
    if not cookie_token:
        return None
    found = stored_sessions.session_by_token_hash(db, hash_token(cookie_token))
    return found if found is not None and found.study_id == study.id else None


def _same_id(held: ParticipantSession, recruit: Recruitment) -> bool:
    return (held.platform, held.platform_id) == (recruit.platform, recruit.platform_id)


def _holds(db: Session, known: ParticipantSession, cookie_token: str | None) -> bool:
    """Whether the arrival's cookie is a token of ``known`` (the browser that holds the session)."""
    if not cookie_token:
        return False
    holder = stored_sessions.session_by_token_hash(db, hash_token(cookie_token))
    return holder is not None and holder.id == known.id


def _resume_without_writing(
    db: Session, study: Study, known: ParticipantSession, recruit: Recruitment, cookie_token: str | None
) -> Arrival | None:
    """ "Already completed", "elsewhere", or the cookie's own token back; None if a new token
    is needed."""
    holds = _holds(db, known, cookie_token)
    if not holds and not entry_guard.may_resume_by_id(study, known, recruit):
        return Arrival("elsewhere", study.name, study.language)
    if known.status == "finished" and not _questionnaire_due(study, known):
        redirect = completion.completion_redirect(study, known)
        return Arrival(
            "completed", study.name, study.language, completion_code=known.completion_code, redirect_url=redirect
        )
    if holds:
        assert cookie_token is not None
        return Arrival("session", study.name, study.language, token=cookie_token)
    return None


def _questionnaire_due(study: Study, known: ParticipantSession) -> bool:
    """A finished session still owes the study's questionnaire (the last required page)."""
    return protocol_of(study.protocol).on("questionnaire") and known.questionnaire_at is None


def _resume(
    db: Session, study: Study, known: ParticipantSession, recruit: Recruitment, cookie_token: str | None
) -> Arrival:
    quick = _resume_without_writing(db, study, known, recruit, cookie_token)
    if quick is not None:
        return quick
    if db_entry.access_tokens_of(db, known.id) >= entry_guard.MAX_ARRIVAL_TOKENS:
        return Arrival("elsewhere", study.name, study.language)  # the researcher can still issue a link
    token = new_token()
    db_entry.add_access_token(db, known.id, hash_token(token))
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


def issue_access_link(factory: sessionmaker[Session], session_id: int, base_url: str) -> str:
    """A new link to the session for its participant (who cannot resume it in a new browser):
    a further access token, shown once; the session's other tokens stay valid."""
    with transaction(factory) as db:
        participant_session = stored_sessions.session_for_update(db, session_id)
        if participant_session is None:
            raise NotFound(f"no session has id {session_id}")
        token = new_token()
        db_entry.add_access_token(db, participant_session.id, hash_token(token))
    return f"{base_url.rstrip('/')}/s/{token}"
