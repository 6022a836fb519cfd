"""Live agents: a session's agent rebuilt from the database, cached per process, and the
per-session locks.

A session's live agent is rebuilt from its seed, configuration and accepted answers alone
(replay), so a reload, a second tab or a server restart resumes at the same pending question.
Live agents are cached per process; the cache is checked against the stored answer count on
every request. A cached agent that is behind (another server process stored answers since) is
moved forward with just the answers it missed; one that cannot be is rebuilt.

A replay checks that it asks the question each stored answer was given to (its ``query_digest``);
on another machine signature it may not, and then the session goes on from the last good state
with the rest of the stored answers kept but skipped (``LiveAgents._diverged``,
``app.services.participant.skips``).

The per-session lock only orders requests within one process; across processes the database
decides (see ``app.services.participant.manager``).
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from app.core.agent import Agent
from app.core.algorithms import AgentConfig, AtfqState
from app.core.gridworld import GridMap
from app.core.machine import machine_signature
from app.core.numerics import NUMERICS, Speedups
from app.core.randomness import TrialRandomness
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, SessionAnswer
from app.services.operations import telemetry
from app.services.participant import events
from app.services.participant.errors import ReplayDiverged, SessionBroken, SessionNotFound
from app.services.participant.skips import applied_count, applied_rows, is_skipped, skips_of, stored_index, with_skip
from app.services.participant.snapshots import Snapshots
from app.services.participant.tokens import hash_token
from app.services.participant.transactions import transaction
from app.services.participant.wire import WireError, answer_from_wire, query_digest

logger = logging.getLogger(__name__)

# Run on the session row inside load's transaction; it raises to refuse the request.
SessionCheck = Callable[[Session, ParticipantSession], None]

MAX_CACHED_AGENTS = 256  # ~1 MB each (network, Adam state, memories)
MAX_CACHED_SESSION_IDS = 4096  # token hash -> session id: a session's id never changes


def grid_of(participant_session: ParticipantSession) -> GridMap:
    return GridMap.from_ascii(participant_session.map_art.split("\n"))


def config_of(participant_session: ParticipantSession) -> AgentConfig:
    return AgentConfig.for_algorithm(
        participant_session.algorithm,
        participant_session.setting,
        p_btfq=participant_session.p_btfq,
        p_rec=participant_session.p_rec,
        p_atfq=participant_session.p_atfq,
        atfq_state=participant_session.atfq_state,
    )


def numerics_of(participant_session: ParticipantSession) -> Speedups:
    """The session's numerics; ``SessionBroken`` if this version cannot replay the session."""
    numerics = NUMERICS.get(participant_session.numerics)
    if numerics is None:  # stored by a version that knows numerics this one does not
        raise SessionBroken(f"this session's numerics {participant_session.numerics!r} are unknown to this version")
    if participant_session.atfq_state not in {state.value for state in AtfqState}:
        raise SessionBroken(f"this session's atfq_state {participant_session.atfq_state!r} is unknown to this version")
    return numerics


def plan_key(participant_session: ParticipantSession) -> tuple[object, ...]:
    """What a session's agent is built from besides its answers. A study edited before its first
    answer re-plans its unanswered sessions (app.services.studies.edit): a cached agent of another
    plan is not the session's any more, in whichever process it was cached."""
    s = participant_session
    return (s.algorithm, s.setting, s.p_btfq, s.p_rec, s.p_atfq, s.atfq_state, s.map_art, s.seed, s.numerics)


def built_from(participant_session: ParticipantSession) -> tuple[object, ...]:
    """What a session's live agent is built from besides its answers: its plan and the ranges of
    answers its replay skips."""
    return (*plan_key(participant_session), tuple(skips_of(participant_session)))


def new_agent(participant_session: ParticipantSession) -> Agent:
    """The session's agent before any answer."""
    randomness = TrialRandomness.for_trial(participant_session.seed, 0)
    numerics = numerics_of(participant_session)
    grid = grid_of(participant_session)
    return Agent(config_of(participant_session), randomness, grid, record_events=True, speedups=numerics)


def rebuild(participant_session: ParticipantSession, rows: list[SessionAnswer]) -> Agent:
    """The agent as it is after the stored answers ``rows`` that it replays (those outside the
    session's skipped ranges): the live one, by construction. ``ReplayDiverged`` if this machine
    does not ask the question a stored answer was given to."""
    return replay_onto(new_agent(participant_session), applied_rows(participant_session, rows), participant_session.id)


def replay_onto(agent: Agent, rows: list[SessionAnswer], session_id: int) -> Agent:
    """``agent`` advanced by the stored answers ``rows`` (the next ones it has not seen). The
    agent is deterministic, so this equals a rebuild from all the answers — on a machine of the
    signature the answers were given on. Elsewhere the training may take other bits and ask
    another question: an answer stored with the digest of its question is checked against the
    question asked here, and the first that differs raises ``ReplayDiverged`` with the agent as
    it is before it (an answer stored without a digest is checked by its kind only)."""
    for row in rows:
        pending = agent.pending
        if row.query_digest is not None and (pending is None or query_digest(pending) != row.query_digest):
            agent.drain_events()
            raise ReplayDiverged(row.query_index, agent)
        if pending is None:
            raise RuntimeError(f"session {session_id} has answers beyond its end")
        agent.answer(answer_from_wire(pending, row.kind, row.preference, row.warning))
    agent.drain_events()
    return agent


@dataclass(frozen=True)
class StoredAnswers:
    """Consecutive stored answers of a session that its agent replays (skipped ones left out), the
    first one the agent's answer number ``start``."""

    start: int
    rows: list[SessionAnswer]


class LiveAgents(Mapping[int, Agent]):
    """This process's live agents by session id (read as a mapping), their locks, the lock
    that lets one agent compute at a time, and their snapshots (a rebuild starts from the
    latest one, ``app.services.participant.snapshots``)."""

    def __init__(self, session_factory: sessionmaker[Session]) -> None:
        self._factory = session_factory
        self.snapshots = Snapshots(session_factory)
        self._agents: OrderedDict[int, Agent] = OrderedDict()  # least recently used first
        # session id -> what its cached agent was built from besides the answers (built_from)
        self._built_from: dict[int, tuple[object, ...]] = {}
        self._locks: dict[int, threading.Lock] = {}
        self._guard = threading.Lock()
        self._session_ids: OrderedDict[str, int] = OrderedDict()  # by token hash, least recent first
        # One participant's agent computes at a time in this process (the dashboard's replays and
        # simulation runs are not counted here). Training is Python-bound (one torch
        # thread, the GIL): threads training side by side gain nothing, and every torch call
        # gives the GIL away and waits to win it back, which made a contended answer take ~10x
        # its solo time. Waiting here blocks without the GIL; database work still overlaps.
        # Several worker processes (`jpal serve --workers`) compute in parallel.
        self.compute = threading.Lock()

    def __getitem__(self, session_id: int) -> Agent:
        return self._agents[session_id]

    def __iter__(self) -> Iterator[int]:
        return iter(self._agents)

    def __len__(self) -> int:
        return len(self._agents)

    def lock_for(self, session_id: int) -> threading.Lock:
        """The lock that orders this process's requests to one session."""
        with self._guard:
            return self._locks.setdefault(session_id, threading.Lock())

    def session_id(self, token: str) -> int:
        """The session's id, remembered per token: it orders the requests (``lock_for``) before
        anything is read, and every request reads the row itself afterwards (``load``), so a
        session deleted meanwhile is still found missing there."""
        token_hash = hash_token(token)
        with self._guard:
            known = self._session_ids.get(token_hash)
            if known is not None:
                self._session_ids.move_to_end(token_hash)
                return known
        with transaction(self._factory, read_only=True) as db:
            participant_session = stored_sessions.session_by_token_hash(db, token_hash)
            if participant_session is None:
                raise SessionNotFound("no session has this link")
            session_id = participant_session.id
        with self._guard:
            self._session_ids[token_hash] = session_id
            while len(self._session_ids) > MAX_CACHED_SESSION_IDS:
                self._session_ids.popitem(last=False)
        return session_id

    def load(self, token: str, check: SessionCheck | None = None) -> tuple[ParticipantSession, StoredAnswers]:
        """The session row and the stored answers the cached agent has not seen (all of them if
        nothing is cached), read in one transaction; ``check`` (if given) runs on the row first,
        in that transaction, and raises to refuse the request."""
        with transaction(self._factory, read_only=True) as db:
            participant_session = stored_sessions.session_by_token_hash(db, hash_token(token))
            if participant_session is None:
                raise SessionNotFound("no session has this link")
            if check is not None:
                check(db, participant_session)
            cached = self._cached(participant_session)
            start = 0
            if cached is not None and cached.answers_received <= applied_count(participant_session):
                start = cached.answers_received
            answers = _answers_upto(db, participant_session, start)
            db.expunge(participant_session)
        return participant_session, answers

    def _cached(self, participant_session: ParticipantSession) -> Agent | None:
        """The cached agent of the session if it was built from what the row says now: the same
        plan (a study edited before its first answer re-plans its sessions) and the same skipped
        ranges (a process that has not seen a divergence recorded by another one holds an agent
        of another history)."""
        cached = self._agents.get(participant_session.id)
        if cached is not None and self._built_from.get(participant_session.id) != built_from(participant_session):
            self.forget(participant_session.id)
            return None
        return cached

    def agent_for(self, participant_session: ParticipantSession, answers: StoredAnswers) -> Agent:
        """The cached agent if it has seen exactly the stored answers; else the cached agent moved
        forward by the answers it missed (stored by another process); else a replayed one. A
        replay that diverges (``ReplayDiverged``) goes on from its last good state; the divergence
        is recorded on the session (``_diverged``)."""
        session_id, count = participant_session.id, applied_count(participant_session)
        cached = self._cached(participant_session)
        if cached is not None and cached.answers_received == count:
            self._agents.move_to_end(session_id)
            return cached
        catch_up = cached is not None and answers.start == cached.answers_received < count
        if catch_up and len(answers.rows) != count - answers.start:
            catch_up = False  # a gap in the stored answers: rebuild, which will report it
        snapshot = None
        if not catch_up:
            if answers.start != 0 or len(answers.rows) != count:
                with transaction(self._factory, read_only=True) as db:
                    answers = _answers_upto(db, participant_session)
            snapshot = self.snapshots.stored(participant_session) if count else None
        try:
            try:
                with self.compute:
                    if catch_up:
                        assert cached is not None
                        agent = replay_onto(cached, answers.rows, session_id)
                    else:
                        agent = self._rebuilt(participant_session, answers.rows, snapshot)
            except ReplayDiverged as divergence:
                agent = self._diverged(participant_session, divergence)  # a write: not under the compute lock
        except (WireError, RuntimeError) as error:
            self.forget(session_id)  # a cached agent may be half moved forward
            self._mark_failed(participant_session.id)
            raise SessionBroken(
                f"this session's answers could not be replayed ({error}); it has been marked failed"
            ) from error
        except BaseException:
            self.forget(session_id)  # likewise: never cache an agent stopped halfway
            raise
        self._remember(participant_session, agent)
        return agent

    def _rebuilt(
        self, participant_session: ParticipantSession, rows: list[SessionAnswer], snapshot: bytes | None
    ) -> Agent:
        """The agent after ``rows`` (the ones it replays): the snapshot's agent moved on by the
        answers after it, or, without a usable snapshot (or if its answers do not fit it), all of
        them replayed. A divergence after the snapshot is raised as it is: the snapshot's bytes
        are the newest state known good, and a replay from the start on this machine could
        only leave the record earlier."""
        if snapshot is not None:
            config, grid = config_of(participant_session), grid_of(participant_session)
            restored = self.snapshots.restore(
                participant_session, snapshot, config, grid, numerics_of(participant_session)
            )
            if restored is not None:
                try:
                    return replay_onto(restored, rows[restored.answers_received :], participant_session.id)
                except (WireError, RuntimeError) as error:
                    logger.warning(
                        "session %d: answers do not replay onto its snapshot (%s)", participant_session.id, error
                    )
        return replay_onto(new_agent(participant_session), rows, participant_session.id)

    def _diverged(self, participant_session: ParticipantSession, divergence: ReplayDiverged) -> Agent:
        """Record that the replay left the stored log at answer ``divergence.index``: the stored
        answers from it to the stored count are kept and skipped from now on (``replay_skips``),
        the log gets a ``divergence`` entry and the question asked now; the session goes on with
        the agent as it was before that answer (the last good state). ``participant_session`` (the
        caller's detached row) is updated to match."""
        agent = divergence.agent
        assert isinstance(agent, Agent)
        session_id, index = participant_session.id, divergence.index
        here = machine_signature().slug
        with transaction(self._factory) as db:
            stored = stored_sessions.session_for_update(db, session_id)
            if stored is None:
                raise SessionNotFound("no session has this link")
            if not is_skipped(stored, index):  # another process may have recorded it meanwhile
                count = stored.answers_count
                stored.replay_skips = with_skip(stored, index)
                log = [events.diverged(index, count, stored.machine, here)]
                if agent.pending is not None:
                    log.append(events.served(agent.pending, stored_index(stored, agent.answers_received), agent.grid))
                stored_sessions.append_events(db, stored, log)
            events_count = stored.events_count
        if not is_skipped(participant_session, index):
            participant_session.replay_skips = with_skip(participant_session, index)
        participant_session.events_count = events_count
        telemetry.session_diverged(
            session_id, index, participant_session.answers_count, participant_session.machine, here
        )
        return agent

    def answered(self, session_id: int, agent: Agent) -> None:
        """An answer of the session was committed (called under its lock): maybe snapshot the agent."""
        self.snapshots.after_answer(session_id, agent)

    def _remember(self, participant_session: ParticipantSession, agent: Agent) -> None:
        """Cache a live agent (with the skipped ranges it was built with); the least recently used
        ones go first (a rebuild is exact)."""
        session_id = participant_session.id
        self._agents[session_id] = agent
        self._built_from[session_id] = built_from(participant_session)
        self._agents.move_to_end(session_id)
        while len(self._agents) > MAX_CACHED_AGENTS:
            dropped, _agent = self._agents.popitem(last=False)
            self._built_from.pop(dropped, None)

    def _mark_failed(self, session_id: int) -> None:
        with transaction(self._factory) as db:
            stored = stored_sessions.session_by_id(db, session_id, lock=True)
            if stored is not None:
                stored.status = "failed"
        telemetry.session_failed(session_id)

    def forget(self, session_id: int) -> None:
        """Drop the session's cached agent (it is ahead of the database, or damaged)."""
        self._agents.pop(session_id, None)
        self._built_from.pop(session_id, None)

    def forget_all(self) -> None:
        """Drop every cached agent (as a restart would)."""
        self._agents.clear()
        self._built_from.clear()


def _answers_upto(db: Session, participant_session: ParticipantSession, start: int = 0) -> StoredAnswers:
    """The answers the agent replays from its answer number ``start`` on (its count of answers,
    which lags the stored query index by the skipped ranges before it), up to those the row
    counts, no more: another process may have stored further ones since the row was read (on
    PostgreSQL every statement sees the newest commits), and the agent must match the row it is
    reported with."""
    count = participant_session.answers_count
    first = stored_index(participant_session, start)
    rows = [] if first >= count else list(stored_sessions.answers_of(db, participant_session.id, first, count))
    return StoredAnswers(start, applied_rows(participant_session, rows))
