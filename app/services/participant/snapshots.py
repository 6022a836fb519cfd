"""Snapshots of the live agents (app.core.snapshot), so that a rebuild after a restart, or on
another server process, replays only the answers after the latest one instead of all of them.

A snapshot is a cache of what the stored answers already determine, never the record: the
answer is committed (and acknowledged) first; then, at most every ``SNAPSHOT_EVERY`` answers and
only at an episode gate (the only place an agent can be saved), a background thread takes the
session's lock, snapshots the live agent if it has not moved on meanwhile, and stores it in its
own transaction. A snapshot that is missing, of another app version, damaged, or that does not
fit the session is passed over and the agent is rebuilt from all its answers, as without one.
"""

from __future__ import annotations

import logging
import threading
from queue import Queue
from typing import NamedTuple

from sqlalchemy.orm import Session, sessionmaker

from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.gridworld import GridMap
from app.core.numerics import Speedups
from app.core.snapshot import SnapshotUnreadable, at_episode_gate, restore, snapshot_bytes
from app.db import snapshots as stored_snapshots
from app.db.models import ParticipantSession
from app.resources import version
from app.services.participant.transactions import transaction

logger = logging.getLogger(__name__)

SNAPSHOT_EVERY = 20  # answers at least between two snapshots of a session (~1 MB each, ~5 ms)


class _Job(NamedTuple):
    """Snapshot ``agent`` (None: drop the session's snapshot) if it still has ``answers``."""

    session_id: int
    agent: Agent | None
    answers: int
    lock: threading.Lock | None


class Snapshots:
    """This process's snapshot taker (a background thread) and the restore of a stored snapshot."""

    def __init__(self, factory: sessionmaker[Session], every: int = SNAPSHOT_EVERY) -> None:
        self._factory = factory
        self.every = every
        self.app_version = version()
        self._latest: dict[int, int] = {}  # session id -> answers of its latest snapshot known here
        self._jobs: Queue[_Job] = Queue()
        self._thread: threading.Thread | None = None
        self._start_guard = threading.Lock()

    # ---- taking ------------------------------------------------------------------------------

    def after_answer(self, session_id: int, agent: Agent, lock: threading.Lock) -> None:
        """Called once an answer is committed, under the session's ``lock``: schedule a snapshot
        if the agent waits at an episode gate ``every`` answers or more after the last one; a
        finished session's snapshot is dropped (it takes no more answers)."""
        if agent.pending is None:
            if self._latest.pop(session_id, None) is not None:
                self._schedule(_Job(session_id, None, 0, None))
            return
        answers = agent.answers_received
        if not at_episode_gate(agent) or answers - self._latest.get(session_id, 0) < self.every:
            return
        self._latest[session_id] = answers
        self._schedule(_Job(session_id, agent, answers, lock))

    def _schedule(self, job: _Job) -> None:
        with self._start_guard:
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="agent-snapshots", daemon=True)
                self._thread.start()
        self._jobs.put(job)

    def wait(self) -> None:
        """Block until every scheduled snapshot is stored or given up (tests, benchmarks)."""
        self._jobs.join()

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                self._take(*job)
            except Exception:  # a lost snapshot only makes a later rebuild replay more answers
                logger.warning("session %d: agent snapshot not stored", job.session_id, exc_info=True)
            finally:
                self._jobs.task_done()

    def _take(self, session_id: int, agent: Agent | None, answers: int, lock: threading.Lock | None) -> None:
        if agent is None or lock is None:
            with transaction(self._factory) as db:
                stored_snapshots.delete_snapshot(db, session_id)
            return
        with lock:  # the agent is not moved on while it is read
            if agent.answers_received != answers or not at_episode_gate(agent):
                return  # the next answer came first: the next gate will do
            data = snapshot_bytes(agent)
        with transaction(self._factory) as db:
            stored = stored_snapshots.snapshot_answers(db, session_id)
            if stored is None or stored < answers:
                stored_snapshots.replace_snapshot(db, session_id, answers, self.app_version, data)

    # ---- restoring ---------------------------------------------------------------------------

    def stored(self, participant_session: ParticipantSession) -> bytes | None:
        """The session's usable stored snapshot (this version's, within its answers), if any."""
        with transaction(self._factory, read_only=True) as db:
            row = stored_snapshots.latest_snapshot(
                db, participant_session.id, self.app_version, participant_session.answers_count
            )
            return None if row is None else bytes(row.data)

    def restore(
        self,
        participant_session: ParticipantSession,
        data: bytes,
        config: AgentConfig,
        grid: GridMap,
        speedups: Speedups,
    ) -> Agent | None:
        """The agent ``data`` holds, for the session (of ``config``, ``grid`` and ``speedups``);
        None, logged, if the snapshot cannot be used."""
        try:
            agent = restore(data, config, grid, speedups)
        except SnapshotUnreadable as error:
            logger.warning(
                "session %d: agent snapshot not used (%s); replaying all answers", participant_session.id, error
            )
            return None
        if agent.answers_received > participant_session.answers_count:
            logger.warning("session %d: agent snapshot ahead of the answers; replaying all", participant_session.id)
            return None
        self._latest[participant_session.id] = max(self._latest.get(participant_session.id, 0), agent.answers_received)
        return agent
