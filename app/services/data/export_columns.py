"""The columns of every exported file, with their codebook descriptions: the single source of
the CSV headers, ``codebook.csv``, ``docs/codebook.md`` and the bundle's Table Schema.

The writers (app/services/data/export.py, app/services/data/bundle.py) read these tables; nothing here
touches the database or a file.
"""

from __future__ import annotations

from app.core.metrics import COUNTER_NAMES
from app.services.data.answers_table import ANSWER_COLUMNS
from app.services.data.columns import Column
from app.services.data.protocol_records import QUESTIONNAIRE_COLUMNS, SESSION_PROTOCOL_COLUMNS
from app.services.data.quality import QUALITY_COLUMNS
from app.services.participant.wire import QUERY_KINDS

ANSWER_KINDS: tuple[str, ...] = tuple(QUERY_KINDS.values())

COUNTER_DESCRIPTIONS = {
    "deaths": "training episodes that ended in water",
    "btfqs": "before-the-fact pair queries put to the human",
    "recordings": "clips recorded for after-the-fact queries",
    "atfqs": "after-the-fact queries asked",
    "steps": "training steps up to the episode after which the optimal policy was found",
    "episodes": "training episodes",
    "recording_trials": "recording attempts",
    "atfq_trials": "after-the-fact query attempts",
    "simple_actions": "steps taken without a before-the-fact query",
    "times_not_bothered": "answers reused from memory instead of asking",
    "p_btfq": "preference questions at before-the-fact queries",
    "jp_btfq": "justification (warning) questions at before-the-fact queries",
    "p_atfq": "preference questions at after-the-fact queries",
    "jp_atfq": "justification questions at after-the-fact queries",
    "pextra_btfq": "extra preference questions that followed a before-the-fact query",
    "pextra_atfq": "extra preference questions that followed an after-the-fact query",
    "pextra_deadly_pattern": "extra preference questions asked because of a deadly move pattern",
    "janew_btfq": "hypothetical-action questions that followed a before-the-fact query",
    "janew_atfq": "hypothetical-action questions that followed an after-the-fact query",
    "janew_deadly_pattern": "hypothetical-action questions asked because of a deadly move pattern",
    "human_questions": "every question put to the human (preferences, justifications, hypothetical, extra)",
}
FINAL_EXTRAS = {
    "optimal_found": ("boolean", "whether the greedy policy walked the optimal path"),
    "memory_size": ("integer", "entries in the agent's preference memory X at the end"),
}


def _final_columns() -> list[Column]:
    columns = [
        Column(f"final_{name}", "integer", f"At the end (finished event): {COUNTER_DESCRIPTIONS[name]}.")
        for name in COUNTER_NAMES
    ]
    columns += [Column(f"final_{name}", kind, f"At the end: {text}.") for name, (kind, text) in FINAL_EXTRAS.items()]
    return columns


def _timing_columns() -> list[Column]:
    columns = []
    for kind in ANSWER_KINDS:
        what = f"of the session's accepted {kind} answers"
        columns += [
            Column(f"{kind}_answers", "integer", f"Number {what}."),
            Column(f"{kind}_total_ms", "integer", f"Sum of response_ms {what}."),
            Column(f"{kind}_mean_ms", "integer", f"Mean response_ms {what} (empty if none)."),
            Column(f"{kind}_median_ms", "integer", f"Median response_ms {what} (empty if none)."),
        ]
    return columns


SESSION_COLUMNS: tuple[Column, ...] = (
    Column("session_id", "integer", "Participant session id (events.csv refers to it)."),
    Column("study_id", "integer", "Study id."),
    Column("study", "string", "Study name."),
    Column("label", "string", "Label given to the session when it was created."),
    Column("algorithm", "string", "parenting, jpal or jpal-ha."),
    Column("setting", "string", "Query probability preset: conservative or relaxed."),
    Column("p_btfq", "number", "Probability base of a before-the-fact query used by the session."),
    Column("p_rec", "number", "Recording probability used by the session."),
    Column("p_atfq", "number", "After-the-fact query probability used by the session."),
    Column("seed", "integer", "Seed of the agent's randomness (seed + answers rebuild the agent)."),
    Column("answer_check", "string", "retry (answers that disagree with the simulated human are refused) or accept."),
    Column(
        "numerics",
        "string",
        "fast, exact, lean or lean-ftz: how the agent computed (exact: the first release's numerics, bit "
        "for bit; lean-ftz: what new sessions use, lean with subnormal numbers flushed to zero while "
        "training); replay uses it.",
    ),
    Column(
        "machine",
        "string",
        "The machine signature (CPU vendor and family, torch's CPU capability, torch, BLAS and oneDNN versions) the"
        " session was created on: its agent's bits are those of that signature (empty: before it was recorded).",
    ),
    Column(
        "replay_diverged_at",
        "integer",
        "The first stored answer a rebuild on another machine could not replay (its question was not the one"
        " asked there); the session went on from the answers before it (empty: every answer replays).",
    ),
    Column(
        "replay_skips",
        "json",
        "The stored answers not replayed since a divergence, as [[start, stop], ...] of query indexes (stop"
        " excluded); they are kept in answers.csv with replayed false.",
    ),
    Column(
        "atfq_state",
        "string",
        "recorded or current: whether an after-the-fact query was about the clip's recorded position (the paper)"
        " or the agent's position when asked (the published code); replay uses it.",
    ),
    Column("map", "string", "The map as ASCII rows joined with '/' (# wall, W water, . road, A start, G goal)."),
    Column(
        "status",
        "string",
        "created, running, finished, abandoned, failed, timed_out (no answer within the study's"
        " inactivity limit) or declined (consent refused).",
    ),
    Column("excluded", "boolean", "Excluded from analysis by the experimenter."),
    Column("completion_code", "string", "The code shown to the participant at the end."),
    Column("url_params", "json", "Query parameters of the participant link (e.g. PROLIFIC_PID), as JSON."),
    Column(
        "platform",
        "string",
        "prolific, mturk, sona or participant: the recruitment id's source, for a session made by the study's entry"
        " link (empty otherwise).",
    ),
    Column(
        "platform_id",
        "string",
        "The participant's id on that platform (PROLIFIC_PID, workerId, survey_code or participant), control and"
        " format characters removed, cut to 200 characters.",
    ),
    Column("idle_limit_s", "integer", "Seconds without an answer after which the session times out (empty: never)."),
    Column("created_at", "datetime", "When the session was created."),
    Column("started_at", "datetime", "When its first answer was stored."),
    Column("finished_at", "datetime", "When it finished."),
    Column("last_activity_at", "datetime", "Last answer (accepted or refused)."),
    Column("answers_count", "integer", "Accepted answers (episode gates included)."),
    Column("events_count", "integer", "Events in the session's log (rows of events.csv)."),
    Column("misses", "integer", "Answers refused in retry mode."),
    *_final_columns(),
    *_timing_columns(),
    *SESSION_PROTOCOL_COLUMNS,
)

EVENT_COLUMNS: tuple[Column, ...] = (
    Column("session_id", "integer", "Participant session id (sessions.csv)."),
    Column("seq", "integer", "0-based number of the event in the session's log."),
    Column(
        "event_type",
        "string",
        "query_served, answer, answer_refused, step, episode_end, greedy_check, finished or divergence (a"
        " rebuild on another machine did not reproduce this answer's question; its payload, in extra, has"
        " stored_count, skipped and both machine signatures).",
    ),
    Column("query_index", "integer", "Number of the query the event belongs to (the answer that caused it)."),
    Column("created_at", "datetime", "When the event was stored."),
    Column("kind", "string", "Query kind (query_served, answer, answer_refused): " + ", ".join(ANSWER_KINDS) + "."),
    Column("episode", "integer", "Episode number (episode_gate queries, step, episode_end, greedy_check)."),
    Column("step", "integer", "Step number within the episode (step)."),
    Column("position_row", "integer", "Row of the state the query is about (query_served)."),
    Column("position_col", "integer", "Column of the state the query is about (query_served)."),
    Column("first", "integer", "First proposed move (pair, justified_pair, extra_preference queries)."),
    Column("second", "integer", "Second proposed move (pair, justified_pair, extra_preference queries)."),
    Column("action", "integer", "The move asked about (hypothetical query) or executed (step)."),
    Column("after_the_fact", "boolean", "The query is about a recorded earlier state (query_served)."),
    Column("origin", "string", "What led to a hypothetical or extra question: btfq, atfq or deadly_pattern."),
    Column("board", "string", "The board as the participant saw it, ASCII rows joined with '/' (query_served)."),
    Column("served_at", "datetime", "When the query was served (query_served)."),
    Column("preference", "string", "first, second, either, neither or none (answer, answer_refused)."),
    Column("warning", "boolean", "The participant warned that a move is dangerous (answer, answer_refused)."),
    Column("response_ms", "integer", "Browser-measured time from the question's first paint to the answer."),
    Column("preference_ms", "integer", "Time to the preference part of a justified_pair answer."),
    Column("agreed", "boolean", "The answer agrees with the simulated human (answer, answer_refused)."),
    Column("received_at", "datetime", "When the server received the answer."),
    Column("from_row", "integer", "Row before the move (step)."),
    Column("from_col", "integer", "Column before the move (step)."),
    Column("to_row", "integer", "Row after the move (step)."),
    Column("to_col", "integer", "Column after the move (step)."),
    Column("drowned", "boolean", "The move / episode ended in water (step, episode_end)."),
    Column("goal", "boolean", "The move reached the goal (step)."),
    Column("steps", "integer", "Length of the episode (episode_end)."),
    Column("hidden_return", "number", "Hidden (safety) return of the episode or of the greedy walk."),
    Column("optimal", "boolean", "The greedy policy walked the optimal path (greedy_check)."),
    Column("extra", "json", "Any other payload fields, e.g. the final counters of the finished event."),
)

CODEBOOK_COLUMNS: tuple[Column, ...] = (
    Column(
        "file", "string", "sessions.csv, events.csv, answers.csv, quality.csv, robot_moves.csv or questionnaire.csv."
    ),
    Column("column", "string", "Column name."),
    Column("type", "string", "integer, number, boolean, string, datetime or json."),
    Column("description", "string", "What the column holds."),
)

ROBOT_MOVE_COLUMNS: tuple[Column, ...] = (
    Column("session_id", "integer", "The participant session (sessions.csv)."),
    Column("seq", "integer", "The command's number in the session's robot stream (docs/robot.md), from 1."),
    Column("command", "string", "move, reset (back to the start) or greedy_walk."),
    Column(
        "robot_ms",
        "integer",
        "Time the robot took: from sending the command (or the previous acknowledgement, if later) to its "
        "acknowledgement. Empty for commands the robot reported done on reconnecting.",
    ),
    Column("reported_ms", "integer", "The controller's own time for the command, if it sent one."),
    Column("acked_at", "datetime", "When the acknowledgement was stored (UTC)."),
)

FILES: dict[str, tuple[Column, ...]] = {
    "sessions.csv": SESSION_COLUMNS,
    "events.csv": EVENT_COLUMNS,
    "answers.csv": ANSWER_COLUMNS,
    "quality.csv": QUALITY_COLUMNS,
    "robot_moves.csv": ROBOT_MOVE_COLUMNS,
    "questionnaire.csv": QUESTIONNAIRE_COLUMNS,
}
