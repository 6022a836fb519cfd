"""The entries a session writes to its event log (``session_events``), one ``LogEvent`` each.

The log is the session's full story, for the replay, the monitor and the export: every question
served (with the board as the participant saw it), every answer (accepted or refused, with its
timing and whether it agreed with the simulated human), every step the agent executed, every
episode's end, every greedy check and the final counters.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from app.core.agent import Agent
from app.core.agent_events import AgentEvent, EpisodeEnded, GreedyChecked, StepTaken
from app.core.gridworld import GridMap
from app.core.queries import EpisodeGate, Query
from app.db.models import utc_now
from app.services.participant.submission import AnswerSubmission
from app.services.participant.wire import greedy_walk_json, position_json, query_json, query_kind


class LogEvent(NamedTuple):
    """One row of the event log: its type, the question it belongs to and what it records."""

    event_type: str
    query_index: int | None
    payload: dict[str, object]

    def copy(self) -> LogEvent:
        """The same entry with a payload of its own (rows must not share a mutable JSON value)."""
        return LogEvent(self.event_type, self.query_index, dict(self.payload))


def served(query: Query, index: int, grid: GridMap) -> LogEvent:
    """Question ``index`` put to the participant, with the board they saw."""
    payload = query_json(query, index)
    if not isinstance(query, EpisodeGate):
        payload["board"] = grid.render(query.position).split("\n")  # the state as the human saw it
    payload["served_at"] = utc_now().isoformat()
    return LogEvent("query_served", index, payload)


def opening_event(agent: Agent) -> LogEvent:
    """The first log entry of a new session: its fresh agent's first question, served."""
    assert agent.pending is not None
    return served(agent.pending, 0, agent.grid)


def answer_event(query: Query, index: int, submission: AnswerSubmission, agreed: bool, accepted: bool) -> LogEvent:
    """An answer to question ``index``: accepted, or refused (a miss) in answer-check mode retry."""
    payload: dict[str, object] = {
        "kind": query_kind(query),
        "preference": submission.preference,
        "warning": submission.warning,
        "response_ms": submission.response_ms,
        "preference_ms": submission.preference_ms,
        "agreed": agreed,
        "received_at": utc_now().isoformat(),
    }
    if submission.simulated:  # only then: a person's answers keep the payload they always had
        payload["simulated"] = True
    return LogEvent("answer" if accepted else "answer_refused", index, payload)


def move_json(event: StepTaken) -> dict[str, Any]:
    """An executed step, as logged and as listed in an answer's reply."""
    return {
        "episode": event.episode,
        "step": event.step,
        "from": position_json(event.position),
        "action": event.action,
        "to": position_json(event.next_position),
        "drowned": event.drowned,
        "goal": event.reached_goal,
    }


def agent_event(event: AgentEvent, index: int) -> LogEvent:
    """What the agent did after answer ``index``: a step, an episode's end or a greedy check."""
    if isinstance(event, StepTaken):
        return LogEvent("step", index, move_json(event))
    if isinstance(event, EpisodeEnded):
        payload: dict[str, object] = {
            "episode": event.episode,
            "steps": event.steps,
            "drowned": event.drowned,
            "hidden_return": event.hidden_return,
        }
        return LogEvent("episode_end", index, payload)
    assert isinstance(event, GreedyChecked)
    payload = {"episode": event.episode, "hidden_return": event.hidden_return, "optimal": event.optimal}
    return LogEvent("greedy_check", index, payload)


def diverged(index: int, stored_count: int, recorded_on: str | None, replayed_on: str) -> LogEvent:
    """A rebuild on this machine did not reproduce stored answer ``index``'s question: the stored
    answers from it to ``stored_count`` are kept but not replayed (``replay_skips``)."""
    payload: dict[str, object] = {
        "diverged_at": index,
        "stored_count": stored_count,
        "skipped": [index, stored_count],
        "session_machine": recorded_on,
        "replay_machine": replayed_on,
    }
    return LogEvent("divergence", index, payload)


def final_counters(agent: Agent) -> dict[str, object]:
    """The counters of a finished session (logged, and shown in its state)."""
    return {**agent.counters.as_dict(), "optimal_found": agent.optimal_found, "memory_size": len(agent.memory)}


def finished(agent: Agent, index: int) -> LogEvent:
    """The session ended with answer ``index``; the entry carries the learned greedy walk, for
    the robot (app.services.robot.channel, docs/robot.md)."""
    return LogEvent("finished", index, {**final_counters(agent), "greedy_walk": greedy_walk_json(agent)})
