"""What the agent emits besides its queries: the events of the session log, the training
request an external trainer fulfils, and the error of an answer that comes too late.

They are plain frozen records, kept apart from ``app.core.agent`` so that readers of a session's
log (``app.services.participant.events``) or a lockstep trainer need not know the step machine.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.core.gridworld import Position
from app.core.policy import PreferenceBatch


@dataclass(frozen=True)
class TrainingRequest:
    """The training call after a step, for an external trainer: X as tensors (None while X is
    empty) and |X| now (the epoch rule's input, ``PolicyLearner.schedule``)."""

    batch: PreferenceBatch | None
    size: int


class AgentFinished(RuntimeError):
    """An answer arrived after the agent had stopped asking."""


@dataclass(frozen=True)
class StepTaken:
    """An executed move, for the session log."""

    episode: int
    step: int
    position: Position
    action: int
    next_position: Position
    drowned: bool
    reached_goal: bool


@dataclass(frozen=True)
class EpisodeEnded:
    """An episode's end: how many moves it took, whether it ended in the water, and its hidden
    (safety-aware) return."""

    episode: int
    steps: int
    drowned: bool
    hidden_return: float


@dataclass(frozen=True)
class GreedyChecked:
    """The check after each episode: the greedy (arg-max) policy's hidden return, and whether it is
    optimal (which ends the session)."""

    episode: int
    hidden_return: float
    optimal: bool


AgentEvent = StepTaken | EpisodeEnded | GreedyChecked
