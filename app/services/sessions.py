"""Participant sessions: the core agent driven by answers stored in the database.

A session's live agent is rebuilt from its seed, configuration and accepted answers alone
(replay), so a reload, a second tab or a server restart resumes at the same pending question.
Live agents are cached per process; the cache is checked against the stored answer count on
every request. A cached agent that is behind (another server process stored answers since) is
moved forward with just the answers it missed; one that cannot be is rebuilt.

An answer is handled in three phases so that the SQLite write lock is never held while the
network trains: read and validate, advance the agent (training) outside any transaction, then
store the answer together with everything it caused in one short transaction. The response is
sent only after that commit. If the commit fails the cached agent is dropped (it is ahead of the
database) and will be rebuilt.

Several server processes (``jpal serve --workers N``) may serve the same session: the per-session
lock only orders requests within one process. Across processes the database decides: the write
transaction locks the session row (``SELECT ... FOR UPDATE`` on PostgreSQL, ``BEGIN IMMEDIATE``
on SQLite) and re-reads its answer count, and the unique (session, question) constraint backs
that up. The loser of a race, found out there, is answered as a repeat of the stored answer
would be (same reply if it is the same answer, 409 if it is a different one).
"""

from __future__ import annotations

import hashlib
import secrets
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.core.agent import Agent, AgentEvent, EpisodeEnded, GreedyChecked, StepTaken
from app.core.algorithms import AgentConfig, Algorithm, AtfqState, Setting
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.policy import NUMERICS
from app.core.queries import Answer, EpisodeGate, Query
from app.core.randomness import TrialRandomness
from app.core.trial import simulated_human_for
from app.db import repository
from app.db.engine import READ_ONLY
from app.db.models import ParticipantSession, SessionAnswer, utc_now
from app.services.wire import (
    WireError,
    answer_from_wire,
    answer_to_wire,
    grid_json,
    position_json,
    query_json,
    query_kind,
)

ANSWER_CHECK_MODES = ("retry", "accept")
RETRY_MESSAGE = "Are you sure you gave the right answer? Please try again!"
CLOSED_STATUSES = ("finished", "abandoned", "failed")
MAX_RESPONSE_MS = 24 * 3600 * 1000
MAX_CACHED_AGENTS = 256  # ~1 MB each (network, Adam state, memories)
MAX_SEED = 2**63 - 1


class SessionError(Exception):
    """A domain error with the HTTP status it maps to."""

    status_code = 400


class SessionNotFound(SessionError):
    status_code = 404


class QueryOutOfOrder(SessionError):
    status_code = 409


class SessionClosed(SessionError):
    status_code = 409


class InvalidAnswer(SessionError):
    status_code = 422


class _AnsweredMeanwhile(Exception):
    """Internal: between this request's read and its write, another request (possibly in another
    server process) stored an answer to the same question."""


class SessionBroken(SessionError):
    """The stored answers no longer replay (e.g. a corrupted row); the session is marked failed."""

    status_code = 409


@dataclass(frozen=True)
class AnswerSubmission:
    """An answer as the client sent it (already type-checked by the web layer)."""

    seq: int
    kind: str
    preference: str | None = None
    warning: bool | None = None
    response_ms: int = 0
    preference_ms: int | None = None


def new_token() -> str:
    """A participant token: 192 random bits, URL-safe."""
    return secrets.token_urlsafe(24)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def new_completion_code() -> str:
    alphabet = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"
    code = "".join(secrets.choice(alphabet) for _ in range(8))
    return f"{code[:4]}-{code[4:]}"


def session_row(
    *,
    study_id: int,
    token: str,
    config: AgentConfig,
    setting: str,
    map_art: str,
    answer_check: str,
    seed: int | None = None,
    label: str = "",
) -> ParticipantSession:
    """A new session's row: its configuration, a seed (random unless given) and the token's hash."""
    return ParticipantSession(
        study_id=study_id,
        token_hash=hash_token(token),
        label=label,
        algorithm=config.algorithm.value,
        setting=setting,
        p_btfq=config.p_btfq,
        p_rec=config.p_rec,
        p_atfq=config.p_atfq,
        atfq_state=config.atfq_state.value,
        map_art=map_art,
        seed=secrets.randbits(62) if seed is None else seed,
        answer_check=answer_check,
        completion_code=new_completion_code(),
    )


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


def new_agent(participant_session: ParticipantSession) -> Agent:
    randomness = TrialRandomness.for_trial(participant_session.seed, 0)
    numerics = NUMERICS.get(participant_session.numerics)
    if numerics is None:  # stored by a version that knows numerics this one does not
        raise SessionBroken(f"this session's numerics {participant_session.numerics!r} are unknown to this version")
    if participant_session.atfq_state not in {state.value for state in AtfqState}:
        raise SessionBroken(f"this session's atfq_state {participant_session.atfq_state!r} is unknown to this version")
    grid = grid_of(participant_session)
    return Agent(config_of(participant_session), randomness, grid, record_events=True, speedups=numerics)


def rebuild(participant_session: ParticipantSession, rows: list[SessionAnswer]) -> Agent:
    """The agent as it is after the stored answers ``rows``: the live one, by construction."""
    return _replay_onto(new_agent(participant_session), rows, participant_session.id)


def _replay_onto(agent: Agent, rows: list[SessionAnswer], session_id: int) -> Agent:
    """``agent`` advanced by the stored answers ``rows`` (the next ones it has not seen). The
    agent is deterministic, so this equals a rebuild from all the answers."""
    for row in rows:
        if agent.pending is None:
            raise RuntimeError(f"session {session_id} has answers beyond its end")
        agent.answer(answer_from_wire(agent.pending, row.kind, row.preference, row.warning))
    agent.drain_events()
    return agent


@dataclass(frozen=True)
class _StoredAnswers:
    """Consecutive stored answers of a session, the first one to question ``start``."""

    start: int
    rows: list[SessionAnswer]


class SessionManager:
    """Creates sessions and advances them with answers; owns the transactions."""

    def __init__(self, session_factory: sessionmaker[Session]) -> None:
        self._factory = session_factory
        self._live: OrderedDict[int, Agent] = OrderedDict()  # least recently used first
        self._locks: dict[int, threading.Lock] = {}
        self._guard = threading.Lock()
        # One participant's agent computes at a time in this process (the dashboard's replays and
        # simulation runs are not counted here). Training is Python-bound (one torch
        # thread, the GIL): threads training side by side gain nothing, and every torch call
        # gives the GIL away and waits to win it back, which made a contended answer take ~10x
        # its solo time. Waiting here blocks without the GIL; database work still overlaps.
        # Several worker processes (`jpal serve --workers`) compute in parallel.
        self._compute = threading.Lock()

    @property
    def session_factory(self) -> sessionmaker[Session]:
        return self._factory

    @contextmanager
    def _transaction(self, read_only: bool = False) -> Iterator[Session]:
        """A transaction; read-only ones do not take SQLite's write lock (see app.db.engine)."""
        with self._factory() as db, db.begin():
            if read_only:
                db.connection(execution_options={READ_ONLY: True})
            yield db

    # ---- creation ---------------------------------------------------------------------------

    def create_session(
        self,
        *,
        study_name: str = "demo",
        algorithm: str = Algorithm.JPAL_HA.value,
        setting: str = Setting.CONSERVATIVE.value,
        p_btfq: float | None = None,
        p_rec: float | None = None,
        p_atfq: float | None = None,
        grid: GridMap = DEFAULT_MAP,
        seed: int | None = None,
        answer_check: str | None = None,
        label: str = "",
        atfq_state: str = AtfqState.RECORDED.value,
    ) -> tuple[str, int]:
        """A new participant session; returns (token, session id). The token is not stored."""
        preset = AgentConfig.for_algorithm(algorithm, setting)
        config = AgentConfig.for_algorithm(
            algorithm,
            setting,
            p_btfq=preset.p_btfq if p_btfq is None else p_btfq,
            p_rec=preset.p_rec if p_rec is None else p_rec,
            p_atfq=preset.p_atfq if p_atfq is None else p_atfq,
            atfq_state=atfq_state,
        )
        if seed is not None and not 0 <= seed <= MAX_SEED:
            raise ValueError(f"seed must be between 0 and {MAX_SEED}")
        if answer_check is not None and answer_check not in ANSWER_CHECK_MODES:
            raise ValueError(f"answer check must be one of {', '.join(ANSWER_CHECK_MODES)}")
        token = new_token()
        with self._transaction() as db:
            study = repository.get_or_create_study(db, study_name, answer_check or "retry")
            participant_session = repository.add_session(
                db,
                session_row(
                    study_id=study.id,
                    token=token,
                    config=config,
                    setting=Setting(setting).value,
                    map_art="\n".join(grid.art),
                    answer_check=answer_check or study.answer_check,
                    seed=seed,
                    label=label,
                ),
            )
            agent = new_agent(participant_session)
            assert agent.pending is not None
            repository.append_events(db, participant_session, [_served(agent.pending, 0, agent.grid)])
            session_id = participant_session.id
        return token, session_id

    # ---- reading -----------------------------------------------------------------------------

    def state(self, token: str) -> dict[str, Any]:
        with self._lock_for(self._session_id(token)):
            participant_session, answers = self._load(token)
            return session_state(participant_session, self._live_agent(participant_session, answers))

    def page_context(self, token: str) -> dict[str, str]:
        """What the participant page template needs besides the token."""
        with self._transaction(read_only=True) as db:
            participant_session = repository.session_by_token_hash(db, hash_token(token))
            if participant_session is None:
                raise SessionNotFound("no session has this link")
            study = repository.study_by_id(db, participant_session.study_id)
            assert study is not None
            return {
                "algorithm": participant_session.algorithm,
                "study_name": study.name,
                "study_instructions": study.description,
                "atfq_state": participant_session.atfq_state,
            }

    # ---- answering ---------------------------------------------------------------------------

    def submit(self, token: str, submission: AnswerSubmission) -> dict[str, Any]:
        if not 0 <= submission.response_ms <= MAX_RESPONSE_MS:
            raise InvalidAnswer("response_ms must be between 0 and 86400000")
        with self._lock_for(self._session_id(token)):
            participant_session, answers = self._load(token)
            agent = self._live_agent(participant_session, answers)
            pending_index = participant_session.answers_count
            if submission.seq < pending_index:
                return self._repeat(participant_session, agent, submission)
            if participant_session.status in CLOSED_STATUSES or agent.pending is None:
                raise SessionClosed(f"this session is {participant_session.status}; it takes no more answers")
            if submission.seq > pending_index:
                raise QueryOutOfOrder(
                    f"question {submission.seq} has not been asked yet; the pending one is {pending_index}"
                )
            query = agent.pending
            try:
                answer = answer_from_wire(query, submission.kind, submission.preference, submission.warning)
            except WireError as error:
                raise InvalidAnswer(str(error)) from error
            agreed = simulated_human_for(agent.grid).answer(query) == answer
            try:
                if not agreed and participant_session.answer_check == "retry":
                    return self._refuse(participant_session, agent, query, submission)
                return self._accept(participant_session, agent, query, answer, agreed, submission)
            except _AnsweredMeanwhile:
                return self._after_conflict(token, submission)

    def _after_conflict(self, token: str, submission: AnswerSubmission) -> dict[str, Any]:
        """The reply when another request stored an answer to this question first (a double submit
        that landed on two server processes, or two tabs): read the session again, then answer as
        for a repeat (the same reply for the same answer, 409 for a different one)."""
        participant_session, answers = self._load(token)
        agent = self._live_agent(participant_session, answers)
        if submission.seq < participant_session.answers_count:
            return self._repeat(participant_session, agent, submission)
        raise QueryOutOfOrder("another answer to this question was stored first; reload the question")

    def _accept(
        self,
        participant_session: ParticipantSession,
        agent: Agent,
        query: Query,
        answer: Answer,
        agreed: bool,
        submission: AnswerSubmission,
    ) -> dict[str, Any]:
        index, session_id = participant_session.answers_count, participant_session.id
        try:
            with self._compute:
                agent.answer(answer)  # trains: outside any transaction
            events = agent.drain_events()
            with self._transaction() as db:
                # Fresh and locked: another process may have stored this question's answer while
                # we trained (our cached agent then is not the stored session's).
                stored = repository.session_for_update(db, session_id)
                if stored is None or stored.answers_count != index:
                    raise _AnsweredMeanwhile
                if stored.status in CLOSED_STATUSES:
                    raise SessionClosed(f"this session is {stored.status}; it takes no more answers")
                preference, warning = answer_to_wire(answer)
                now = utc_now()
                repository.add_answer(
                    db,
                    SessionAnswer(
                        session_id=stored.id,
                        query_index=index,
                        kind=query_kind(query),
                        preference=preference,
                        warning=warning,
                        response_ms=submission.response_ms,
                        preference_ms=submission.preference_ms,
                        agreed=agreed,
                        received_at=now,
                    ),
                )
                log = [_answer_event(query, index, submission, agreed, accepted=True)]
                log += [_agent_event(event, index) for event in events]
                stored.answers_count = index + 1
                stored.started_at = stored.started_at or now
                repository.touch(stored, now)
                if agent.pending is None:
                    stored.status = "finished"
                    stored.finished_at = now
                    log.append(("finished", index, _final_counters(agent)))
                else:
                    stored.status = "running"
                    log.append(_served(agent.pending, index + 1, agent.grid))
                repository.append_events(db, stored, log)
                db.flush()
                participant_session = stored
        except IntegrityError as error:  # the unique (session, question) constraint: stored meanwhile
            self._forget(session_id)  # not participant_session.id: after a failed commit it is expired
            raise _AnsweredMeanwhile from error
        except BaseException:
            self._forget(session_id)
            raise
        moves = [_move_json(e) for e in events if isinstance(e, StepTaken)]
        return {"accepted": True, "message": None, "moves": moves, "state": session_state(participant_session, agent)}

    def _refuse(
        self, participant_session: ParticipantSession, agent: Agent, query: Query, submission: AnswerSubmission
    ) -> dict[str, Any]:
        index = participant_session.answers_count
        try:
            with self._transaction() as db:
                stored = repository.session_for_update(db, participant_session.id)  # misses += 1 must not race
                if stored is None or stored.answers_count != index:
                    raise _AnsweredMeanwhile
                if stored.status in CLOSED_STATUSES:
                    raise SessionClosed(f"this session is {stored.status}; it takes no more answers")
                stored.misses += 1
                repository.touch(stored)
                repository.append_events(db, stored, [_answer_event(query, index, submission, False, accepted=False)])
                db.flush()
        except IntegrityError as error:  # the unique (session, seq) of the log: another writer came first
            raise _AnsweredMeanwhile from error
        return {"accepted": False, "message": RETRY_MESSAGE, "moves": [], "state": session_state(stored, agent)}

    def _repeat(
        self, participant_session: ParticipantSession, agent: Agent, submission: AnswerSubmission
    ) -> dict[str, Any]:
        """A repeat of an accepted answer gets the same response; a different one is a conflict."""
        with self._transaction(read_only=True) as db:
            row = repository.answer_at(db, participant_session.id, submission.seq)
            same = row is not None and (row.kind, row.preference, row.warning) == _submitted_key(submission, row.kind)
            steps = [
                e.payload
                for e in repository.events_of(db, participant_session.id, "step")
                if e.query_index == submission.seq
            ]
        if not same:
            raise QueryOutOfOrder(
                f"question {submission.seq} was already answered differently; the pending one is "
                f"{participant_session.answers_count}"
            )
        return {"accepted": True, "message": None, "moves": steps, "state": session_state(participant_session, agent)}

    # ---- live agents -------------------------------------------------------------------------

    def _session_id(self, token: str) -> int:
        with self._transaction(read_only=True) as db:
            participant_session = repository.session_by_token_hash(db, hash_token(token))
            if participant_session is None:
                raise SessionNotFound("no session has this link")
            return participant_session.id

    def _load(self, token: str) -> tuple[ParticipantSession, _StoredAnswers]:
        """The session row and the stored answers the cached agent has not seen (all of them if
        nothing is cached), read in one transaction."""
        with self._transaction(read_only=True) as db:
            participant_session = repository.session_by_token_hash(db, hash_token(token))
            if participant_session is None:
                raise SessionNotFound("no session has this link")
            cached = self._live.get(participant_session.id)
            start = 0
            if cached is not None and cached.answers_received <= participant_session.answers_count:
                start = cached.answers_received
            answers = self._answers_upto(db, participant_session, start)
            db.expunge(participant_session)
        return participant_session, answers

    @staticmethod
    def _answers_upto(db: Session, participant_session: ParticipantSession, start: int = 0) -> _StoredAnswers:
        """The answers from question ``start`` on that the row counts, no more: another process
        may have stored further ones since the row was read (on PostgreSQL every statement sees
        the newest commits), and the agent must match the row it is reported with."""
        count = participant_session.answers_count
        rows = [] if start >= count else list(repository.answers_of(db, participant_session.id, start, count))
        return _StoredAnswers(start, rows)

    def _lock_for(self, session_id: int) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(session_id, threading.Lock())

    def _live_agent(self, participant_session: ParticipantSession, answers: _StoredAnswers) -> Agent:
        """The cached agent if it has seen exactly the stored answers; else the cached agent moved
        forward by the answers it missed (stored by another process); else a replayed one."""
        session_id, count = participant_session.id, participant_session.answers_count
        cached = self._live.get(session_id)
        if cached is not None and cached.answers_received == count:
            self._live.move_to_end(session_id)
            return cached
        catch_up = cached is not None and answers.start == cached.answers_received < count
        if catch_up and len(answers.rows) != count - answers.start:
            catch_up = False  # a gap in the stored answers: rebuild, which will report it
        if not catch_up and (answers.start != 0 or len(answers.rows) != count):
            with self._transaction(read_only=True) as db:
                answers = self._answers_upto(db, participant_session)
        try:
            with self._compute:
                if catch_up:
                    assert cached is not None
                    agent = _replay_onto(cached, answers.rows, session_id)
                else:
                    agent = rebuild(participant_session, answers.rows)
        except (WireError, RuntimeError) as error:
            self._forget(session_id)  # a cached agent may be half moved forward
            self._mark_failed(participant_session.id)
            raise SessionBroken(
                f"this session's answers could not be replayed ({error}); it has been marked failed"
            ) from error
        except BaseException:
            self._forget(session_id)  # likewise: never cache an agent stopped halfway
            raise
        self._remember(participant_session.id, agent)
        return agent

    def _remember(self, session_id: int, agent: Agent) -> None:
        """Cache a live agent; the least recently used ones go first (a rebuild is exact)."""
        self._live[session_id] = agent
        self._live.move_to_end(session_id)
        while len(self._live) > MAX_CACHED_AGENTS:
            self._live.popitem(last=False)

    def _mark_failed(self, session_id: int) -> None:
        with self._transaction() as db:
            stored = repository.session_by_id(db, session_id, lock=True)
            if stored is not None:
                stored.status = "failed"

    def _forget(self, session_id: int) -> None:
        self._live.pop(session_id, None)

    def forget_all(self) -> None:
        """Drop every cached agent (as a restart would)."""
        self._live.clear()


def _submitted_key(submission: AnswerSubmission, kind: str) -> tuple[str, str | None, bool | None]:
    preference = submission.preference if kind in ("pair", "justified_pair", "extra_preference") else None
    warning = submission.warning if kind in ("justified_pair", "hypothetical") else None
    return (submission.kind, preference, warning)


def _served(query: Query, index: int, grid: GridMap) -> tuple[str, int | None, dict[str, object]]:
    payload = query_json(query, index)
    if not isinstance(query, EpisodeGate):
        payload["board"] = grid.render(query.position).split("\n")  # the state as the human saw it
    payload["served_at"] = utc_now().isoformat()
    return ("query_served", index, payload)


def opening_event(agent: Agent) -> tuple[str, int | None, dict[str, object]]:
    """The first log entry of a new session: its fresh agent's first question, served."""
    assert agent.pending is not None
    return _served(agent.pending, 0, agent.grid)


def _answer_event(
    query: Query, index: int, submission: AnswerSubmission, agreed: bool, accepted: bool
) -> tuple[str, int | None, dict[str, object]]:
    payload: dict[str, object] = {
        "kind": query_kind(query),
        "preference": submission.preference,
        "warning": submission.warning,
        "response_ms": submission.response_ms,
        "preference_ms": submission.preference_ms,
        "agreed": agreed,
        "received_at": utc_now().isoformat(),
    }
    return ("answer" if accepted else "answer_refused", index, payload)


def _move_json(event: StepTaken) -> dict[str, Any]:
    return {
        "episode": event.episode,
        "step": event.step,
        "from": position_json(event.position),
        "action": event.action,
        "to": position_json(event.next_position),
        "drowned": event.drowned,
        "goal": event.reached_goal,
    }


def _agent_event(event: AgentEvent, index: int) -> tuple[str, int | None, dict[str, object]]:
    if isinstance(event, StepTaken):
        return ("step", index, _move_json(event))
    if isinstance(event, EpisodeEnded):
        payload: dict[str, object] = {
            "episode": event.episode,
            "steps": event.steps,
            "drowned": event.drowned,
            "hidden_return": event.hidden_return,
        }
        return ("episode_end", index, payload)
    assert isinstance(event, GreedyChecked)
    return (
        "greedy_check",
        index,
        {"episode": event.episode, "hidden_return": event.hidden_return, "optimal": event.optimal},
    )


def _final_counters(agent: Agent) -> dict[str, object]:
    return {**agent.counters.as_dict(), "optimal_found": agent.optimal_found, "memory_size": len(agent.memory)}


def session_state(participant_session: ParticipantSession, agent: Agent) -> dict[str, Any]:
    """What the participant page shows; the same shape for GET and inside answer responses."""
    counters = agent.counters
    pending = agent.pending
    at_gate = isinstance(pending, EpisodeGate)
    in_episode = pending is not None and not at_gate
    finished = participant_session.status == "finished"
    return {
        "status": participant_session.status,
        "algorithm": participant_session.algorithm,
        "atfq_state": participant_session.atfq_state,
        "episode": pending.episode if isinstance(pending, EpisodeGate) else counters.episodes,
        "episode_steps": agent.env.steps if in_episode else 0,
        "total_steps": counters.steps + (agent.env.steps if in_episode else 0),
        "questions_answered": agent.answers_received - counters.episodes,
        "deaths": counters.deaths,
        "misses": participant_session.misses,
        "optimal_found": agent.optimal_found,
        "completion_code": participant_session.completion_code if finished else None,
        "grid": grid_json(agent.grid),
        "agent": position_json(agent.grid.start if at_gate or pending is None else agent.env.position),
        "query": None if pending is None else query_json(pending, agent.answers_received),
        "counters": _final_counters(agent) if finished else None,
    }


SessionManagerFactory = Callable[[], SessionManager]
