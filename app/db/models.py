"""Tables: studies, participant sessions, their accepted answers, and their ordered event log."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    false,
    true,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from app.db import MAX_PLATFORM_ID, MAX_STUDY_NAME
from app.db.entry_keys import new_entry_key


def utc_now() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    pass


class Study(Base):
    """A study: what its participant sessions run. ``algorithms`` lists one or several
    algorithms, assigned to new sessions in a balanced rotation."""

    __tablename__ = "studies"
    __table_args__ = (Index("ix_studies_entry_key", "entry_key", unique=True),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(MAX_STUDY_NAME), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    answer_check: Mapped[str] = mapped_column(String(16), default="retry")  # retry | accept
    algorithms: Mapped[list[str]] = mapped_column(JSON, default=lambda: ["jpal-ha"])
    setting: Mapped[str] = mapped_column(String(16), default="conservative")
    p_btfq: Mapped[float | None] = mapped_column(Float, nullable=True)  # None: the setting's value
    p_rec: Mapped[float | None] = mapped_column(Float, nullable=True)
    p_atfq: Mapped[float | None] = mapped_column(Float, nullable=True)
    map_art: Mapped[str | None] = mapped_column(Text, nullable=True)  # None: Island Navigation
    # which cell an after-the-fact query is about, for every session (app.core.algorithms.AtfqState)
    atfq_state: Mapped[str] = mapped_column(String(16), default="recorded", server_default="recorded")
    # the language of its participant pages: "en" or a catalogue of locales/ (app/languages.py)
    language: Mapped[str] = mapped_column(String(16), default="en", server_default="en")
    completion_redirect_url: Mapped[str | None] = mapped_column(String(2000), nullable=True)
    # The robot in the loop (docs/robot.md): wait for the robot's acknowledgements before the next
    # question, how long before a silent robot is reported, and whether the robot shows the position.
    robot_wait: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    robot_timeout_s: Mapped[int] = mapped_column(Integer, default=30, server_default="30")
    robot_shows_position: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    # After this many refused answers to one question, further refusals are counted (misses) but
    # not logged row by row: a client cannot grow the database without bound.
    max_refusals_per_question: Mapped[int] = mapped_column(Integer, default=20, server_default="20")
    # The experimenter who created it (None: made by the CLI or before accounts owned studies;
    # then only admins see it). Others see it if it is shared with them (StudyShare). Accounts
    # are disabled, never deleted, so an owner stays.
    owner_id: Mapped[int | None] = mapped_column(ForeignKey("experimenters.id"), nullable=True, index=True)
    # The study entry link /join/{entry_key} and what it does (docs/running-a-study.md, "Entry
    # link"); see app.services.studies.entry.
    entry_key: Mapped[str] = mapped_column(String(32), default=new_entry_key, server_default="")
    entry_state: Mapped[str] = mapped_column(String(16), default="open", server_default="open")  # open|paused|closed
    max_participants: Mapped[int | None] = mapped_column(Integer, nullable=True)  # None: no quota
    # whether abandoned, excluded, timed-out, declined and failed sessions count for the balance and the quota
    count_inactive: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())
    completion_code_mode: Mapped[str] = mapped_column(String(16), default="random", server_default="random")
    fixed_completion_code: Mapped[str | None] = mapped_column(String(32), nullable=True)
    screenout_redirect_url: Mapped[str | None] = mapped_column(String(2000), nullable=True)
    screenout_code: Mapped[str | None] = mapped_column(String(32), nullable=True)
    seed_policy: Mapped[str] = mapped_column(String(16), default="random", server_default="random")  # random|fixed|list
    seed_list: Mapped[list[int] | None] = mapped_column(JSON, nullable=True)  # fixed: one seed; list: in order
    idle_limit_min: Mapped[int] = mapped_column(Integer, default=30, server_default="30")
    # Who may resume a session by its recruitment id in a new browser (app.services.studies.entry_guard):
    # browser | verified (with the platform's per-submission value) | id (anyone with the id).
    resume_policy: Mapped[str] = mapped_column(String(16), default="verified", server_default="verified")
    # At most this many new sessions per client address in entry_guard.RATE_WINDOW_S (0: no limit).
    entry_rate_limit: Mapped[int] = mapped_column(Integer, default=10, server_default="10")
    require_recruitment_id: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    # A session without an answer or a protocol step after this many minutes no longer counts
    # toward the quota (it frees its place).
    start_deadline_min: Mapped[int] = mapped_column(Integer, default=5, server_default="5")
    # The pages a participant walks through and their texts and questionnaire
    # (app.services.participant.protocol.spec, docs/study-protocol.md); None: the default protocol.
    protocol: Mapped[dict[str, object] | None] = mapped_column(JSON, nullable=True)


class StudyChange(Base):
    """One option of a study changed after its creation: which, from what to what, by whom and
    when (app.services.studies.edit). ``old`` and ``new`` are the stored values as JSON text."""

    __tablename__ = "study_changes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    changed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    # the account, and its name then (kept even if the account is renamed or disabled)
    experimenter_id: Mapped[int | None] = mapped_column(ForeignKey("experimenters.id"), nullable=True)
    username: Mapped[str] = mapped_column(String(100), default="")
    field: Mapped[str] = mapped_column(String(40))
    old: Mapped[str] = mapped_column(Text, default="")
    new: Mapped[str] = mapped_column(Text, default="")
    launched: Mapped[bool] = mapped_column(Boolean, default=False)  # made after the first answer


class Experimenter(Base):
    """A dashboard account. Only an argon2 hash of the password is stored. ``role`` is admin
    (accounts and every study), experimenter (own and shared studies) or viewer (read-only,
    shared studies); a disabled account can neither log in nor use a session it had."""

    __tablename__ = "experimenters"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    username: Mapped[str] = mapped_column(String(100), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    last_login_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    role: Mapped[str] = mapped_column(String(16), default="experimenter", server_default="experimenter")
    disabled_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class StudyShare(Base):
    """A study shared with an account besides its owner (what it may do follows its role)."""

    __tablename__ = "study_shares"

    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    experimenter_id: Mapped[int] = mapped_column(
        ForeignKey("experimenters.id", ondelete="CASCADE"), primary_key=True, index=True
    )


class DashboardSession(Base):
    """One dashboard login. The cookie holds a random id; only its SHA-256 is stored. Deleting
    the row ends the login at once, in every server process (logout, password change, disabling
    the account, `jpal admin sessions --revoke`)."""

    __tablename__ = "dashboard_sessions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    id_hash: Mapped[str] = mapped_column(String(64), unique=True)
    experimenter_id: Mapped[int] = mapped_column(ForeignKey("experimenters.id", ondelete="CASCADE"), index=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    last_seen_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class LoginFailure(Base):
    """One failed dashboard login (or one being checked) counted against a rate-limit key: the
    SHA-256 of ``user:<name>`` or ``address:<ip>``, so that a password typed into the name field
    is not kept. In the database so that every server process sees the same counts; rows older
    than the limit's window are pruned."""

    __tablename__ = "login_failures"
    __table_args__ = (Index("ix_login_failures_key_hash_failed_at", "key_hash", "failed_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    key_hash: Mapped[str] = mapped_column(String(64))
    failed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)


class ParticipantSession(Base):
    """One participant link: its configuration, seed and progress. The token itself is never
    stored, only its SHA-256."""

    __tablename__ = "participant_sessions"
    __table_args__ = (
        # one session per recruitment id and study (NULLs, i.e. no id, never collide)
        Index("ix_participant_sessions_platform_id", "study_id", "platform", "platform_id", unique=True),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    algorithm: Mapped[str] = mapped_column(String(16))
    setting: Mapped[str] = mapped_column(String(16))
    p_btfq: Mapped[float] = mapped_column(Float)
    p_rec: Mapped[float] = mapped_column(Float)
    p_atfq: Mapped[float] = mapped_column(Float)
    map_art: Mapped[str] = mapped_column(Text)
    seed: Mapped[int] = mapped_column(BigInteger)
    answer_check: Mapped[str] = mapped_column(String(16))
    # how the agent computes (app.core.numerics.NUMERICS); replay must use the session's own
    numerics: Mapped[str] = mapped_column(String(16), default="fast", server_default="fast")
    # which cell an after-the-fact query is about (app.core.algorithms.AtfqState); replay uses it
    atfq_state: Mapped[str] = mapped_column(String(16), default="recorded", server_default="recorded")
    status: Mapped[str] = mapped_column(String(16), default="created")
    completion_code: Mapped[str] = mapped_column(String(32))
    answers_count: Mapped[int] = mapped_column(Integer, default=0)
    events_count: Mapped[int] = mapped_column(Integer, default=0)
    misses: Mapped[int] = mapped_column(Integer, default=0)
    excluded: Mapped[bool] = mapped_column(Boolean, default=False)  # set by the experimenter
    url_params: Mapped[dict[str, str]] = mapped_column(JSON, default=dict)  # e.g. PROLIFIC_PID
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    last_activity_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    # The recruitment platform (prolific, mturk, sona, participant) and its id for the
    # participant, when the session came through the entry link with one.
    platform: Mapped[str | None] = mapped_column(String(16), nullable=True)
    platform_id: Mapped[str | None] = mapped_column(String(MAX_PLATFORM_ID), nullable=True)
    # Seconds without an answer after which a created or running session that has been active
    # becomes timed_out (the study's limit when it was made; None: never).
    idle_limit_s: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # The consent page's choice (agreed | declined; None: not asked or not answered yet) and when
    consent_choice: Mapped[str | None] = mapped_column(String(16), nullable=True)
    consent_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    questionnaire_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    # The machine signature (app.core.machine) the session was created on; None: before it was kept.
    machine: Mapped[str | None] = mapped_column(String(200), nullable=True)
    # Stored answers a rebuild could not replay on its machine (their question was not the one
    # this machine's agent asked), as [[start, stop], ...] of query indexes; kept, not replayed
    # (app.services.participant.skips). None: every answer replays.
    replay_skips: Mapped[list[list[int]] | None] = mapped_column(JSON, nullable=True)
    # The experimenter's own walk through the study ("Preview as participant"): never counted for
    # the quota or the balance, left out of the monitor's totals, the exports and the analysis.
    preview: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false(), index=True)


class EntryCreation(Base):
    """A session made at a study's entry link, by which client (a hash of the study's key and the
    client address, never the address): the rate of creation per client is counted from these
    rows, which are dropped once older than the rate's window."""

    __tablename__ = "entry_creations"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    client_hash: Mapped[str] = mapped_column(String(64), index=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class SessionAccessToken(Base):
    """A further token of a session, given when its recruitment id arrives again at the entry
    link (only the SHA-256 is stored, as for the session's own token)."""

    __tablename__ = "session_access_tokens"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("participant_sessions.id", ondelete="CASCADE"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class PageVisit(Base):
    """When a participant first entered and last left one page of the protocol (consent,
    instructions, practice, training, questionnaire, debrief), by the server's clock."""

    __tablename__ = "page_visits"
    __table_args__ = (UniqueConstraint("session_id", "page"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("participant_sessions.id", ondelete="CASCADE"), index=True)
    page: Mapped[str] = mapped_column(String(16))
    entered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    left_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class PracticeAnswer(Base):
    """One attempt at a practice question: never an answer the agent sees (the agent's answers
    are ``session_answers``), kept to see how the tutorial went."""

    __tablename__ = "practice_answers"
    __table_args__ = (UniqueConstraint("session_id", "question", "attempt"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("participant_sessions.id", ondelete="CASCADE"), index=True)
    question: Mapped[int] = mapped_column(Integer)  # 0-based number of the scripted question
    attempt: Mapped[int] = mapped_column(Integer)  # 1 for the first try
    kind: Mapped[str] = mapped_column(String(24))
    preference: Mapped[str | None] = mapped_column(String(16), nullable=True)
    warning: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    correct: Mapped[bool] = mapped_column(Boolean)
    response_ms: Mapped[int] = mapped_column(Integer)
    received_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class QuestionnaireAnswer(Base):
    """The answer to one questionnaire item: a number (Likert point, NASA-TLX 0-100, the index
    of a choice) and/or a text (the choice's label, the free text). A skipped optional item has
    no row."""

    __tablename__ = "questionnaire_answers"
    __table_args__ = (UniqueConstraint("session_id", "item_id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("participant_sessions.id", ondelete="CASCADE"), index=True)
    item_id: Mapped[str] = mapped_column(String(40))
    item_type: Mapped[str] = mapped_column(String(16))
    value_number: Mapped[float | None] = mapped_column(Float, nullable=True)
    value_text: Mapped[str | None] = mapped_column(Text, nullable=True)
    answered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class SessionAnswer(Base):
    """An answer the agent was advanced with. Replaying these in ``query_index`` order rebuilds
    the session; the unique constraint makes a doubled answer impossible."""

    __tablename__ = "session_answers"
    __table_args__ = (UniqueConstraint("session_id", "query_index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("participant_sessions.id", ondelete="CASCADE"), index=True)
    query_index: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(24))
    preference: Mapped[str | None] = mapped_column(String(16), nullable=True)
    warning: Mapped[bool | None] = mapped_column(Boolean, nullable=True)
    response_ms: Mapped[int] = mapped_column(Integer)
    preference_ms: Mapped[int | None] = mapped_column(Integer, nullable=True)
    agreed: Mapped[bool] = mapped_column(Boolean)
    received_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    # The digest of the question answered (app.services.participant.wire.query_digest): a
    # replay checks it asks the same one. None: stored before digests were kept (kind checked only).
    query_digest: Mapped[str | None] = mapped_column(String(16), nullable=True)


class SessionEvent(Base):
    """The session's log, in order: queries served, answers (also refused ones), steps,
    episode ends, greedy checks and the final counters."""

    __tablename__ = "session_events"
    __table_args__ = (UniqueConstraint("session_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("participant_sessions.id", ondelete="CASCADE"), index=True)
    seq: Mapped[int] = mapped_column(Integer)
    event_type: Mapped[str] = mapped_column(String(24))
    query_index: Mapped[int | None] = mapped_column(Integer, nullable=True)
    payload: Mapped[dict[str, object]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class AgentSnapshot(Base):
    """The latest snapshot of a session's agent, taken at an episode gate after ``answers_count``
    answers (app.core.snapshot): a rebuild restores it and replays only the answers after it. It
    is a cache: the answers alone still rebuild the agent, and one from another ``app_version``
    (whose algorithm may differ) is not used."""

    __tablename__ = "agent_snapshots"

    session_id: Mapped[int] = mapped_column(
        ForeignKey("participant_sessions.id", ondelete="CASCADE"), primary_key=True, autoincrement=False
    )
    answers_count: Mapped[int] = mapped_column(Integer)
    app_version: Mapped[str] = mapped_column(String(64))
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class RobotLink(Base):
    """The robot of a session (docs/robot.md): only the SHA-256 of its key is stored. ``seen_at``
    is when the server last heard from the connected controller (hello, ack, ping): one silent
    for 6 s is offline, also with a stale ``connected`` (a killed server); it is also the open
    channel's claim on the key (app.services.robot.channel)."""

    __tablename__ = "robot_links"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("participant_sessions.id", ondelete="CASCADE"), unique=True, index=True
    )
    key_hash: Mapped[str] = mapped_column(String(64), unique=True)
    connected: Mapped[bool] = mapped_column(Boolean, default=False)
    seen_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class RobotAck(Base):
    """A robot command the controller reported done: its number in the session's command stream
    (derived from the event log), its kind, and how long the robot took."""

    __tablename__ = "robot_acks"
    __table_args__ = (UniqueConstraint("session_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("participant_sessions.id", ondelete="CASCADE"), index=True)
    seq: Mapped[int] = mapped_column(Integer)
    command: Mapped[str] = mapped_column(String(16))  # move | reset | greedy_walk
    # from sending (or the previous acknowledgement, whichever is later) to this acknowledgement;
    # None when the controller reported it done on reconnecting (the server did not see it)
    robot_ms: Mapped[int | None] = mapped_column(Integer, nullable=True)
    reported_ms: Mapped[int | None] = mapped_column(Integer, nullable=True)  # the controller's own figure
    acked_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class SimulationRun(Base):
    """A batch of simulated-human trials (from `jpal simulate --save` or the dashboard)."""

    __tablename__ = "simulation_runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    algorithm: Mapped[str] = mapped_column(String(16))
    setting: Mapped[str] = mapped_column(String(16))
    p_btfq: Mapped[float] = mapped_column(Float)
    p_rec: Mapped[float] = mapped_column(Float)
    p_atfq: Mapped[float] = mapped_column(Float)
    trials: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(BigInteger)
    numerics: Mapped[str] = mapped_column(String(16), default="fast", server_default="fast")  # as sessions'
    atfq_state: Mapped[str] = mapped_column(String(16), default="recorded", server_default="recorded")  # as sessions'
    source: Mapped[str] = mapped_column(String(16), default="cli")  # cli | dashboard
    status: Mapped[str] = mapped_column(String(16), default="queued")  # queued|running|finished|failed
    trials_done: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    seconds: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    # Dashboard runs: the server process that runs (or queues) it, and when that process last
    # said it is alive; a run whose heartbeat stopped is failed by the other processes.
    owner: Mapped[str | None] = mapped_column(String(64), nullable=True)
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    # The machine signature (app.core.machine) of the process that computed the run's trials.
    machine: Mapped[str | None] = mapped_column(String(200), nullable=True)


class SimulationTrial(Base):
    """One trial of a run: whether it found the optimal policy and every counter."""

    __tablename__ = "simulation_trials"
    __table_args__ = (UniqueConstraint("run_id", "trial_index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("simulation_runs.id", ondelete="CASCADE"), index=True)
    trial_index: Mapped[int] = mapped_column(Integer)
    optimal_found: Mapped[bool] = mapped_column(Boolean)
    counters: Mapped[dict[str, int]] = mapped_column(JSON)
    seconds: Mapped[float] = mapped_column(Float)


class StudyQualityThresholds(Base):
    """The participant-quality thresholds an experimenter set for a study (app.services.data.quality:
    very fast answers, pauses, the flag's limits). A study without a row uses the defaults."""

    __tablename__ = "study_quality_thresholds"

    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    fast_ms: Mapped[int] = mapped_column(Integer)
    pause_ms: Mapped[int] = mapped_column(Integer)
    min_agreement: Mapped[float] = mapped_column(Float)
    max_fast_share: Mapped[float] = mapped_column(Float)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)


class PlanJob(Base):
    """A plan started from the dashboard (docs/planning.md): what was asked, its progress and, once
    finished, its table and plot. In the database so that every server process shows it; the
    process that runs it beats (``heartbeat_at``) and a plan whose process stopped beating is
    shown failed."""

    __tablename__ = "plan_jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experimenter_id: Mapped[int] = mapped_column(ForeignKey("experimenters.id", ondelete="CASCADE"), index=True)
    request: Mapped[dict[str, Any]] = mapped_column(JSON)  # the parsed form, the human model included
    status: Mapped[str] = mapped_column(String(16), default="running")  # running | finished | failed
    stage: Mapped[str] = mapped_column(String(64), default="")  # "pool jpal-ha", "studies"
    done: Mapped[int] = mapped_column(Integer, default=0)
    total: Mapped[int] = mapped_column(Integer, default=0)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)  # rows and summary lines
    plot_png: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    seconds: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    owner: Mapped[str] = mapped_column(String(64))  # the server process that runs it
    heartbeat_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), default=utc_now)
