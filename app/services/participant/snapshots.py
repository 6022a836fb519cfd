"""Snapshots of the live agents (app.core.snapshot), so that a rebuild after a restart, or on
another server process, replays only the answers after the latest one instead of all of them.

A snapshot is a cache of what the stored answers already determine, never the record: the
answer is committed first; then, at an episode gate (the only place an agent can be saved) at
least ``SNAPSHOT_EVERY_EPOCHS`` epochs of training after the last snapshot, the agent is read
into bytes (about 1 ms, still under the session's lock) and a background thread stores them in its
own transaction, replacing the session's older snapshot. A snapshot that is missing, of another
app version, damaged, or that does not fit the session is passed over and the agent is rebuilt
from all its answers, as without one.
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
from app.services.participant.skips import applied_count
from app.services.participant.transactions import transaction

logger = logging.getLogger(__name__)

# Training epochs at least between two snapshots of a session: about 0.1 s of replay on an idle
# machine. Counted in epochs, not answers: what a replay costs is the training after every step,
# and an answer may be followed by one step or by a hundred. A snapshot is ~1 MB and ~1 ms to read
# out (against 100 epochs of ~1 ms or more), so a lower gate is cheap; it was 300, which let a
# rebuild replay up to 300 epochs plus the episode in progress (benchmarks/rebuild.py compares
# the two over whole sessions, docs/benchmarks.md).
SNAPSHOT_EVERY_EPOCHS = 100


class _Job(NamedTuple):
    """Store ``data``, the session's snapshot after ``answers`` answers (None: drop the session's)."""

    session_id: int
    data: bytes | None
    answers: int


class Snapshots:
    """This process's snapshot taker (a background thread) and the restore of a stored snapshot."""

    def __init__(self, factory: sessionmaker[Session], every_epochs: int = SNAPSHOT_EVERY_EPOCHS) -> None:
        self._factory = factory
        self.every_epochs = every_epochs
        self.app_version = version()
        self._latest: dict[int, int] = {}  # session id -> epochs run by its latest snapshot known here
        self._jobs: Queue[_Job] = Queue()
        self._thread: threading.Thread | None = None
        self._start_guard = threading.Lock()

    # ---- taking ------------------------------------------------------------------------------

    def after_answer(self, session_id: int, agent: Agent) -> None:
        """Called once an answer is committed, under the session's lock: take a snapshot
        if the agent waits at an episode gate ``every_epochs`` epochs or more of training after
        the last one; a finished session's snapshot is dropped (it takes no more answers)."""
        if agent.pending is None:
            if self._latest.pop(session_id, None) is not None:
                self._schedule(_Job(session_id, None, 0))
            return
        answers, epochs = agent.answers_received, agent.policy.epochs_run
        if not at_episode_gate(agent) or epochs - self._latest.get(session_id, 0) < self.every_epochs:
            return
        self._latest[session_id] = epochs
        # Read now, under the session's lock (about 1 ms, once per ``every_epochs`` of training,
        # which take far longer); stored by the background thread.
        self._schedule(_Job(session_id, snapshot_bytes(agent), answers))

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

    def _take(self, session_id: int, data: bytes | None, answers: int) -> None:
        with transaction(self._factory) as db:
            if data is None:
                stored_snapshots.delete_snapshot(db, session_id)
                return
            stored = stored_snapshots.snapshot_answers(db, session_id)
            if stored is None or stored < answers:
                stored_snapshots.replace_snapshot(db, session_id, answers, self.app_version, data)

    # ---- restoring ---------------------------------------------------------------------------

    def stored(self, participant_session: ParticipantSession) -> bytes | None:
        """The session's usable stored snapshot (this version's, within the answers its agent
        replays), if any. A snapshot counts the answers its agent has seen, which lag the stored
        ones by any skipped after a divergence (app.services.participant.skips)."""
        with transaction(self._factory, read_only=True) as db:
            row = stored_snapshots.latest_snapshot(
                db, participant_session.id, self.app_version, applied_count(participant_session)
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
        if agent.answers_received > applied_count(participant_session):
            logger.warning("session %d: agent snapshot ahead of the answers; replaying all", participant_session.id)
            return None
        epochs = agent.policy.epochs_run
        self._latest[participant_session.id] = max(self._latest.get(participant_session.id, 0), epochs)
        return agent
