"""The session manager: reads a session and takes its answers (the answer protocol).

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
would be (same reply if it is the same answer, a conflict if it is a different one).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.core.agent import Agent
from app.core.agent_events import StepTaken
from app.core.algorithms import AgentConfig, Algorithm, AtfqState, Setting
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.oracle import simulated_human_for
from app.core.queries import Answer, Query
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, SessionAnswer, Study, utc_now
from app.languages import N_, SOURCE_LANGUAGE
from app.services.operations import telemetry
from app.services.participant import events, idle, state
from app.services.participant.answer_limits import RateLimitedAnswers
from app.services.participant.creation import SessionPlan, new_session
from app.services.participant.errors import (
    ConsentRequired,
    InvalidAnswer,
    InvalidLanguage,
    QueryOutOfOrder,
    SessionClosed,
    SessionNotFound,
)
from app.services.participant.live import LiveAgents, SessionCheck
from app.services.participant.protocol.spec import protocol_of
from app.services.participant.skips import skips_of
from app.services.participant.submission import MAX_RESPONSE_MS, AnswerSubmission
from app.services.participant.tokens import hash_token
from app.services.participant.transactions import transaction
from app.services.participant.wire import WireError, answer_from_wire, answer_to_wire, query_digest, query_kind

# Sent in English; the participant page translates them (they are in the message catalogue).
RETRY_MESSAGE = N_("Are you sure you gave the right answer? Please try again!")
CAPPED_MESSAGE = N_(
    "This question has been answered wrongly many times. Please contact the experimenter of this study."
)
CLOSED_STATUSES = ("finished", "abandoned", "failed", "timed_out", "declined")


# A check of an answer's session row and its study, run in the transaction that reads the
# session for the answer; it raises to refuse the answer.
AnswerCheck = Callable[[Session, ParticipantSession, Study], None]


def _require_consent(db: Session, participant_session: ParticipantSession, study: Study) -> None:
    """``ConsentRequired`` unless the study asks no consent or the participant agreed; checked in
    the transaction that reads the session for the answer (not one of its own)."""
    if protocol_of(study.protocol).on("consent") and participant_session.consent_choice != "agreed":
        raise ConsentRequired("the consent page comes first: this session takes answers once consent is given")


def _answer_checks(first: AnswerCheck | None) -> SessionCheck:
    """The checks of an answer's session row: the caller's (``first``, e.g. the robot's) and then
    consent, on the study read once for both (the identity map holds a row only while it is
    referenced, so each check reading it would query it again)."""

    def checks(db: Session, participant_session: ParticipantSession) -> None:
        study = stored_sessions.study_of(db, participant_session)
        if first is not None:
            first(db, participant_session, study)
        _require_consent(db, participant_session, study)

    return checks


class _AnsweredMeanwhile(Exception):
    """Internal: between this request's read and its write, another request (possibly in another
    server process) stored an answer to the same question."""


class SessionManager:
    """Creates sessions and advances them with answers; owns the transactions."""

    def __init__(self, session_factory: sessionmaker[Session]) -> None:
        self._factory = session_factory
        self._live = LiveAgents(session_factory)
        # Answers per session and second (app.services.participant.answer_limits): the web app sets the served
        # limit (create_app); a manager used directly (CLI, notebooks, tests) is not throttled.
        self.rate_limit: RateLimitedAnswers | None = None

    @property
    def session_factory(self) -> sessionmaker[Session]:
        return self._factory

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
        language: str | None = None,
    ) -> tuple[str, int]:
        """A new participant session; returns (token, session id). The token is not stored.
        ``language`` is the participant pages' language of a study created here (English if
        None); an existing study keeps its own, and naming another one is an ``InvalidLanguage``."""
        preset = AgentConfig.for_algorithm(algorithm, setting)
        config = AgentConfig.for_algorithm(
            algorithm,
            setting,
            p_btfq=preset.p_btfq if p_btfq is None else p_btfq,
            p_rec=preset.p_rec if p_rec is None else p_rec,
            p_atfq=preset.p_atfq if p_atfq is None else p_atfq,
            atfq_state=atfq_state,
        )
        with transaction(self._factory) as db:
            study = stored_sessions.get_or_create_study(
                db, study_name, answer_check or "retry", language=language or SOURCE_LANGUAGE
            )
            if language is not None and study.language != language:
                raise InvalidLanguage(f"study {study_name!r} is in language {study.language!r}, not {language!r}")
            plan = SessionPlan(config, setting, "\n".join(grid.art), answer_check or study.answer_check, seed, label)
            created = new_session(db, study, plan)
            return created.token, created.row.id

    # ---- reading -----------------------------------------------------------------------------

    def state(self, token: str) -> dict[str, Any]:
        with self._live.lock_for(self._live.session_id(token)):
            participant_session, answers = self._live.load(token)
            idle.expire_if_idle(self._factory, participant_session)  # no query unless past its limit
            return state.session_state(participant_session, self._live.agent_for(participant_session, answers))

    def page_context(self, token: str) -> dict[str, str]:
        """What the participant page template needs besides the token."""
        with transaction(self._factory, read_only=True) as db:
            participant_session = stored_sessions.session_by_token_hash(db, hash_token(token))
            if participant_session is None:
                raise SessionNotFound("no session has this link")
            study = stored_sessions.study_by_id(db, participant_session.study_id)
            assert study is not None
            return {
                "algorithm": participant_session.algorithm,
                "study_name": study.name,
                "study_instructions": study.description,
                "atfq_state": participant_session.atfq_state,
                "language": study.language,
                "preview": "preview" if participant_session.preview else "",  # the experimenter's own walk
            }

    # ---- answering ---------------------------------------------------------------------------

    def submit(self, token: str, submission: AnswerSubmission, check: AnswerCheck | None = None) -> dict[str, Any]:
        """Phase 1: read (``check``, e.g. the robot's, and consent checked in the same
        transaction) and validate; then refuse (a miss), or accept (phases 2 and 3)."""
        if not 0 <= submission.response_ms <= MAX_RESPONSE_MS:
            raise InvalidAnswer("response_ms must be between 0 and 86400000")
        session_id = self._live.session_id(token)
        if self.rate_limit is not None:
            self.rate_limit.take(session_id)
        with self._live.lock_for(session_id):
            participant_session, answers = self._live.load(token, check=_answer_checks(check))
            idle.expire_if_idle(self._factory, participant_session)  # no query unless past its limit
            skips_before = skips_of(participant_session)
            agent = self._live.agent_for(participant_session, answers)
            pending_index = participant_session.answers_count
            if skips_of(participant_session) != skips_before and submission.seq >= pending_index:
                # This request's rebuild left the stored log (another machine): the question the
                # client shows is not the one asked now, so its answer must not be taken for it.
                raise QueryOutOfOrder(
                    "this session was rebuilt on another machine, which asks another question here; reload the question"
                )
            if submission.seq < pending_index:
                return self._repeat(participant_session, agent, submission)
            if participant_session.status in CLOSED_STATUSES or agent.pending is None:
                raise SessionClosed(idle.closed_message(participant_session))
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
        for a repeat (the same reply for the same answer, a conflict for a different one)."""
        participant_session, answers = self._live.load(token)
        agent = self._live.agent_for(participant_session, answers)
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
        """Phase 2: the agent takes the answer and trains, outside any transaction. Phase 3: the
        answer and everything it caused are stored in one short transaction, then replied."""
        index, session_id = participant_session.answers_count, participant_session.id
        try:
            with self._live.compute:
                training_started = time.perf_counter()
                agent.answer(answer)  # trains: outside any transaction
                telemetry.training_done(time.perf_counter() - training_started)
            agent_events = agent.drain_events()
            with transaction(self._factory) as db:
                # Fresh and locked: another process may have stored this question's answer while
                # we trained (our cached agent then is not the stored session's).
                stored = stored_sessions.session_for_update(db, session_id)
                if stored is None or stored.answers_count != index:
                    raise _AnsweredMeanwhile
                if stored.status in CLOSED_STATUSES:
                    raise SessionClosed(f"this session is {stored.status}; it takes no more answers")
                preference, warning = answer_to_wire(answer)
                now = utc_now()
                stored_sessions.add_answer(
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
                        query_digest=query_digest(query),
                    ),
                )
                log = [events.answer_event(query, index, submission, agreed, accepted=True)]
                log += [events.agent_event(event, index) for event in agent_events]
                stored.answers_count = index + 1
                stored.started_at = stored.started_at or now
                stored_sessions.touch(stored, now)
                if agent.pending is None:
                    stored.status = "finished"
                    stored.finished_at = now
                    log.append(events.finished(agent, index))
                else:
                    stored.status = "running"
                    log.append(events.served(agent.pending, index + 1, agent.grid))
                stored_sessions.append_events(db, stored, log)
                db.flush()
                participant_session = stored
        except IntegrityError as error:  # the unique (session, question) constraint: stored meanwhile
            self._live.forget(session_id)  # not participant_session.id: after a failed commit it is expired
            raise _AnsweredMeanwhile from error
        except BaseException:
            self._live.forget(session_id)
            raise
        self._live.answered(session_id, agent)  # after the commit: maybe snapshot it, in the background
        telemetry.answer_stored(session_id, index)
        if participant_session.status == "finished":
            telemetry.session_finished(session_id, index + 1)
        moves = [events.move_json(e) for e in agent_events if isinstance(e, StepTaken)]
        return {
            "accepted": True,
            "message": None,
            "moves": moves,
            "state": state.session_state(participant_session, agent),
        }

    def _refuse(
        self, participant_session: ParticipantSession, agent: Agent, query: Query, submission: AnswerSubmission
    ) -> dict[str, Any]:
        """A disagreeing answer in answer-check mode retry: a miss is counted and logged, the same
        question stays pending."""
        index = participant_session.answers_count
        refused = events.answer_event(query, index, submission, False, accepted=False)
        try:
            with transaction(self._factory) as db:
                stored = stored_sessions.session_for_update(db, participant_session.id)  # misses += 1 must not race
                if stored is None or stored.answers_count != index:
                    raise _AnsweredMeanwhile
                if stored.status in CLOSED_STATUSES:
                    raise SessionClosed(f"this session is {stored.status}; it takes no more answers")
                stored.misses += 1
                stored_sessions.touch(stored)
                # Past the study's cap a refusal is only counted (misses), not logged row by row.
                cap = stored_sessions.refusal_cap(db, stored.study_id)
                logged_before = stored_sessions.refusals_at(db, stored.id, index)
                capped = logged_before >= cap
                if not capped:
                    stored_sessions.append_events(db, stored, [refused])
                db.flush()
        except IntegrityError as error:  # the unique (session, seq) of the log: another writer came first
            raise _AnsweredMeanwhile from error
        # One log line per refusal up to the cap, one more saying the cap is reached, then none
        # (the metric still counts every one): a script hammering one question cannot fill the log.
        telemetry.answer_refused(participant_session.id, index, logged=not capped, cap_reached=logged_before + 1 == cap)
        message = CAPPED_MESSAGE if capped else RETRY_MESSAGE
        return {"accepted": False, "message": message, "moves": [], "state": state.session_state(stored, agent)}

    def _repeat(
        self, participant_session: ParticipantSession, agent: Agent, submission: AnswerSubmission
    ) -> dict[str, Any]:
        """A repeat of an accepted answer gets the same response; a different one is a conflict."""
        with transaction(self._factory, read_only=True) as db:
            row = stored_sessions.answer_at(db, participant_session.id, submission.seq)
            same = row is not None and (row.kind, row.preference, row.warning) == submission.key(row.kind)
            steps = [
                e.payload
                for e in stored_sessions.events_of(db, participant_session.id, "step")
                if e.query_index == submission.seq
            ]
        if not same:
            raise QueryOutOfOrder(
                f"question {submission.seq} was already answered differently; the pending one is "
                f"{participant_session.answers_count}"
            )
        return {
            "accepted": True,
            "message": None,
            "moves": steps,
            "state": state.session_state(participant_session, agent),
        }

    # ---- the cache ---------------------------------------------------------------------------

    def forget_all(self) -> None:
        """Drop every cached agent (as a restart would)."""
        self._live.forget_all()
