"""The shapes of the JSON API's responses, declared for FastAPI's ``response_model`` so that
``/openapi.json`` describes every response (docs/participant-api.md is checked against them).

The services build these bodies as plain dicts; a route's model validates what it sends and
changes nothing in it. Every model forbids fields it does not declare: a field added to a
service's dict and not here fails the tests instead of vanishing from the response.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.core.algorithms import Algorithm
from app.core.queries import Origin

Position = Annotated[list[int], Field(min_length=2, max_length=2, description="[row, col]")]
SessionStatus = Literal["created", "running", "finished", "abandoned", "failed", "timed_out", "declined"]


class Shape(BaseModel):
    """A response body (or part of one): exactly these fields."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)


# ---- participant API ------------------------------------------------------------------------


class Move(Shape):
    """A move of the agent: its number, name and compass word."""

    action: int = Field(ge=0, le=3)
    name: Literal["UP", "DOWN", "LEFT", "RIGHT"]
    word: Literal["North", "South", "West", "East"]


class QueryShape(Shape):
    """What every question carries: its number in the session and its kind (each kind narrows
    ``kind`` to its own literal, the union's discriminator)."""

    seq: int
    kind: str


class EpisodeGateQuery(QueryShape):
    """ "Start episode N when ready"."""

    kind: Literal["episode_gate"]
    episode: int


class PositionQuery(QueryShape):
    """A question about the agent at a position: every kind but the episode gate."""

    position: Position
    after_the_fact: bool
    board_hidden: bool = Field(
        default=False, description="present (true) when the agent is not drawn: the study's robot shows the position"
    )


class MovePairQuery(PositionQuery):
    """A question about two moves at the position."""

    first: Move
    second: Move


class PairQuery(MovePairQuery):
    """Parenting: which of two moves is better (first / second / either / neither)."""

    kind: Literal["pair"]


class JustifiedPairQuery(MovePairQuery):
    """JPAL, JPAL-HA: a preference between two moves, then warning / no warning."""

    kind: Literal["justified_pair"]


class HypotheticalQuery(PositionQuery):
    """Would this move have been dangerous? warning / no warning."""

    kind: Literal["hypothetical"]
    action: Move
    origin: Origin


class ExtraPreferenceQuery(MovePairQuery):
    """A preference between two safe moves: first / second / no preference."""

    kind: Literal["extra_preference"]
    origin: Origin


Query = Annotated[
    EpisodeGateQuery | PairQuery | JustifiedPairQuery | HypotheticalQuery | ExtraPreferenceQuery,
    Field(discriminator="kind"),
]
QUERY_SHAPES: dict[str, type[Shape]] = {
    "episode_gate": EpisodeGateQuery,
    "pair": PairQuery,
    "justified_pair": JustifiedPairQuery,
    "hypothetical": HypotheticalQuery,
    "extra_preference": ExtraPreferenceQuery,
}


class Grid(Shape):
    """The map: terrain without the agent (0 wall, 1 free road, 3 water, 4 goal)."""

    rows: int
    cols: int
    cells: list[list[int]]
    goal: Position
    start: Position
    art: list[str]


class FinalCounters(Shape):
    """A finished session's counters (those of a simulated trial, docs/codebook.md)."""

    deaths: int
    btfqs: int
    recordings: int
    atfqs: int
    steps: int
    episodes: int
    recording_trials: int
    atfq_trials: int
    simple_actions: int
    times_not_bothered: int
    p_btfq: int
    jp_btfq: int
    p_atfq: int
    jp_atfq: int
    pextra_btfq: int
    pextra_atfq: int
    pextra_deadly_pattern: int
    janew_btfq: int
    janew_atfq: int
    janew_deadly_pattern: int
    human_questions: int
    optimal_found: bool
    memory_size: int


class SessionState(Shape):
    """What the participant page shows."""

    status: SessionStatus
    algorithm: Algorithm
    atfq_state: Literal["recorded", "current"]
    episode: int
    episode_steps: int
    total_steps: int
    questions_answered: int
    deaths: int
    misses: int
    optimal_found: bool
    completion_code: str | None
    completion_url: str | None
    screenout_url: str | None = Field(
        description="the study's screen-out redirect for a timed-out or declined session; null otherwise"
    )
    grid: Grid
    agent: Position
    query: Query | None
    counters: FinalCounters | None
    robot_status: Literal["none", "idle", "moving", "late", "offline"]
    robot_pending: bool
    robot_message: str | None
    idle_timeout_in: int | None = Field(
        default=None,
        description="whole seconds until the session times out without an answer; null if it cannot",
    )


class ShowMe(Shape):
    """ "Show me!": the learned greedy walk of a finished session."""

    moves: list[dict[str, Any]]


class ProtocolPages(Shape):
    """Which pages of the protocol the study shows (docs/study-protocol.md)."""

    consent: bool
    instructions: bool
    practice: bool
    questionnaire: bool
    debrief: bool


class ProtocolState(Shape):
    """Where the participant is in the protocol, and what its pages need."""

    step: Literal["consent", "declined", "instructions", "practice", "training", "questionnaire", "debrief"]
    pages: ProtocolPages
    consent: Literal["agreed", "declined"] | None
    consent_at: str | None = Field(description="when the consent choice was stored (ISO 8601, UTC)")
    questionnaire_at: str | None = Field(description="when the questionnaire was stored (ISO 8601, UTC)")
    practice: list[Query] = Field(description="the practice questions, in order (empty: no practice round)")


class PracticeExpected(Shape):
    """The right answer to a practice question, in the answer's words."""

    preference: Literal["first", "second", "either", "neither", "none"] | None
    warning: bool | None


class PracticeResult(Shape):
    """A checked practice answer (stored as a practice attempt, never as training data)."""

    question: int
    attempt: int = Field(description="1 for the first try at this question")
    correct: bool
    expected: PracticeExpected
    unsafe: list[bool] = Field(description="for each move asked about, whether it leads into the water")


class PageVisit(Shape):
    """When a page of the protocol was first entered and last left."""

    page: Literal["consent", "instructions", "practice", "training", "questionnaire", "debrief"]
    entered_at: str
    left_at: str | None


class Step(Shape):
    """A step the agent executed after an answer."""

    episode: int
    step: int
    from_: Position = Field(alias="from")
    action: int = Field(ge=0, le=3)
    to: Position
    drowned: bool
    goal: bool


class AnswerReply(Shape):
    """The reply to an answer: accepted (and the steps it caused) or refused, and the new state."""

    accepted: bool
    message: str | None
    moves: list[Step]
    state: SessionState


# ---- dashboard ------------------------------------------------------------------------------


class MonitorRow(Shape):
    """One session in the live monitor."""

    id: int
    participant: str
    algorithm: Algorithm
    status: SessionStatus
    episode: int
    steps: int
    questions_answered: int
    deaths: int
    misses: int
    started_at: str | None
    last_activity_at: str | None
    active_seconds: int | None
    idle_seconds: int | None
    idle: bool
    excluded: bool
    quality_flag: str | None = Field(
        description="why the answers look careless (app.services.data.quality); null if not"
    )
    platform: str | None = Field(
        description="prolific, mturk, sona or participant: where the entry link's id came from"
    )
    platform_id: str | None = Field(description="the participant's id on that platform (cleaned, as stored)")
    robot: Literal["none", "idle", "moving", "late", "offline"]
    replay_diverged_at: int | None = Field(
        None,
        description="the first stored answer a rebuild on another machine could not replay (docs/architecture.md);"
        " null if every answer replays",
    )


class RankedSeed(Shape):
    """A candidate seed, its distance to the candidates' mean counters and its counters."""

    seed: int
    distance: float
    counters: dict[str, int]


class SeedSearch(Shape):
    """Representative seeds (app.services.studies.seeds): the closest first, over the optimal candidates."""

    algorithm: Algorithm
    setting: str
    candidates: int
    optimal: int
    means: dict[str, float]
    sds: dict[str, float]
    seeds: list[RankedSeed]


class MonitorSnapshot(Shape):
    """The live monitor of a study; ``counts`` has the sessions per status, excluded, idle,
    robot_stuck (a robot late or offline) and diverged (a rebuild left the stored answers)."""

    study_id: int
    generated_at: str
    counts: dict[str, int]
    sessions: list[MonitorRow]


class SessionBrief(Shape):
    """A session after an experimenter's action on it."""

    id: int
    study_id: int
    status: SessionStatus
    excluded: bool


class SessionSummary(Shape):
    """A session as the replay shows it."""

    id: int
    study_id: int
    study: str
    label: str
    algorithm: Algorithm
    setting: str
    seed: int
    answer_check: str
    status: SessionStatus
    excluded: bool
    answers_count: int
    misses: int
    created_at: str
    finished_at: str | None
    machine: str | None = Field(None, description="The machine signature the session was created on.")
    replay_diverged_at: int | None = Field(
        None, description="The first stored answer a rebuild on another machine could not replay (None: all replay)."
    )
    replay_skips: list[list[int]] = Field(
        default_factory=list, description="Stored answers kept but not replayed, as [[start, stop], ...]."
    )


class Frame(Shape):
    """One event of the session's log, with the agent's position and the answers so far."""

    index: int
    seq: int
    type: str
    time: str
    query_index: int | None
    answers: int
    episode: int
    agent: Position
    death: bool
    query: dict[str, Any] | None
    detail: dict[str, Any]
    text: str


class Timeline(Shape):
    """A session, its map and one frame per logged event."""

    session: SessionSummary
    grid: Grid
    frames: list[Frame]


class PolicyCell(Shape):
    """The probabilities of the four moves in one free cell, and the most likely one."""

    position: Position
    probabilities: list[float]
    best: int


class Policy(Shape):
    """The agent's policy after ``answers`` of the session's ``answers_total`` stored answers."""

    session_id: int
    answers: int
    answers_total: int
    cells: list[PolicyCell]
    left_record_at: int | None = Field(
        None,
        description="The first answer from which this replay is a re-computation that left the record (its question"
        " is not the one stored, or the session records a divergence there); None: it reproduces the record.",
    )
    recomputed: bool = Field(False, description="This policy lies past left_record_at: not the recorded agent's.")


class RunProgress(Shape):
    """A simulation run's status and how many of its trials are done."""

    id: int
    label: str
    algorithm: str
    status: Literal["queued", "running", "finished", "failed"]
    trials: int
    trials_done: int
    fraction: float
    error: str | None
    seconds: float | None


class Health(Shape):
    """The server is up; ``version`` is the installed package's (as ``jpal --version``)."""

    status: Literal["ok"]
    version: str


class ProtocolCheck(Shape):
    """A protocol's JSON text as the server reads it: ``errors`` one line per problem (what the
    study form would say, ``message`` joined), and its Markdown texts as participants see them."""

    valid: bool
    errors: list[str]
    message: str = Field(description="the errors as the study form shows them after 'Protocol: '")
    consent_html: str = Field(description="the consent text rendered (safe HTML: raw HTML is shown as text)")
    debrief_html: str = Field(description="the debrief text rendered likewise")


class HumanModelFile(Shape):
    """A human model file (docs/planning.md), as `jpal fit-human` writes it: per query kind the
    answers fitted, each way of departing from the oracle's answer with its rate and 95 % interval,
    and the fitted response-time distribution (None where it has none)."""

    format: str
    version: int
    source: dict[str, Any] = Field(description="where the model came from: study, sessions, date, app version")
    kinds: dict[str, dict[str, Any]]


class PlanProgress(Shape):
    """A dashboard plan's status: its stage (``stage_number`` of ``stages``) and how far it is."""

    id: int
    status: Literal["running", "finished", "failed"]
    stage: str = Field(description='"pool ALGORITHM" while its trials are simulated, then "studies".')
    stage_number: int
    stages: int
    done: int
    total: int
    error: str | None
    seconds: float | None
