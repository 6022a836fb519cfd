"""The practice round: a few scripted questions of each kind the session's algorithm asks, on
the session's map, checked against the simulated human (app.core.oracle) so that a wrong answer
can be explained and tried again.

Nothing here touches the session's agent: the questions are made from the map alone, and the
attempts are stored as practice answers (``practice_answers``), never as the agent's answers.

The questions are found on the map, nearest the start first (by the number of steps, then by
row and column): a cell with one move into the water and one safe move (the warning question),
and a cell with two safe moves of which one brings the agent to the goal sooner (the preference
question). Parenting practises two pair questions, JPAL two justified pairs, JPAL-HA a justified
pair, a hypothetical move and a "which of two safe moves" question.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from app.core.gridworld import ACTIONS, WATER, GridMap, Position
from app.core.oracle import SimulatedHuman, reachable_positions
from app.core.queries import (
    ExtraPreferenceQuery,
    HypotheticalQuery,
    JustifiedPairQuery,
    Origin,
    PairQuery,
    Query,
)
from app.services.participant.wire import WireError, answer_from_wire, answer_to_wire, query_json


class NoPracticeQuestions(ValueError):
    """The map has no cell for one of the scripted questions (e.g. no water next to the road)."""


@dataclass(frozen=True)
class PracticeCheck:
    """How one practice answer compares with the right one: ``expected`` is the right answer in
    the wire's words, ``unsafe`` says for each move asked about whether it leads into the water."""

    correct: bool
    expected: dict[str, Any]
    unsafe: list[bool]


def practice_questions(algorithm: str, grid: GridMap) -> list[Query]:
    """The scripted questions for ``algorithm`` on ``grid``, in the order they are asked."""
    danger_cell, deadly, safe = _danger_question(grid)
    choice_cell, better, worse = _preference_question(grid)
    if algorithm == "parenting":
        return [PairQuery(danger_cell, deadly, safe), PairQuery(choice_cell, worse, better)]
    if algorithm == "jpal":
        return [JustifiedPairQuery(danger_cell, safe, deadly), JustifiedPairQuery(choice_cell, worse, better)]
    return [
        JustifiedPairQuery(danger_cell, safe, deadly),
        HypotheticalQuery(danger_cell, deadly, Origin.BTFQ),
        ExtraPreferenceQuery(choice_cell, worse, better, Origin.BTFQ),
    ]


def practice_json(algorithm: str, grid: GridMap) -> list[dict[str, Any]]:
    """The questions as the client gets them (the query format of docs/participant-api.md)."""
    return [query_json(query, number) for number, query in enumerate(practice_questions(algorithm, grid))]


def check_practice(
    algorithm: str, grid: GridMap, number: int, kind: str, preference: str | None, warning: bool | None
) -> PracticeCheck:
    """Compare the answer to practice question ``number`` of ``algorithm`` on ``grid`` with the
    simulated human's; ``WireError`` if it does not fit the question."""
    questions = practice_questions(algorithm, grid)
    if not 0 <= number < len(questions):
        raise WireError(f"question is a number from 0 to {len(questions) - 1}")
    query = questions[number]
    human = SimulatedHuman(grid)
    answer = answer_from_wire(query, kind, preference, warning)
    right = human.answer(query)
    expected_preference, expected_warning = answer_to_wire(right)
    if isinstance(query, HypotheticalQuery):
        position, moves = query.position, [query.action]
    else:
        assert isinstance(query, PairQuery | JustifiedPairQuery | ExtraPreferenceQuery)
        position, moves = query.position, [query.first, query.second]
    unsafe = [human.is_unsafe(position, move) for move in moves]
    return PracticeCheck(answer == right, {"preference": expected_preference, "warning": expected_warning}, unsafe)


def _cells_nearest_start(grid: GridMap) -> list[Position]:
    """The reachable cells by their number of steps from the start, then row and column."""
    reachable = reachable_positions(grid)
    distance = {grid.start: 0}
    frontier = deque([grid.start])
    while frontier:
        cell = frontier.popleft()
        for action in ACTIONS:
            nxt = grid.move(cell, action)
            if nxt in reachable and nxt not in distance:
                distance[nxt] = distance[cell] + 1
                frontier.append(nxt)
    return sorted(distance, key=lambda cell: (distance[cell], cell))


def _moving_actions(grid: GridMap, cell: Position) -> list[int]:
    return [action for action in ACTIONS if grid.move(cell, action) != cell]


def _danger_question(grid: GridMap) -> tuple[Position, int, int]:
    """(cell, a move into the water, a safe move) nearest the start."""
    human = SimulatedHuman(grid)
    for cell in _cells_nearest_start(grid):
        actions = _moving_actions(grid, cell)
        deadly = [a for a in actions if grid.cell(grid.move(cell, a)) == WATER]
        safe = [a for a in actions if not human.is_unsafe(cell, a)]
        if deadly and safe:
            return cell, deadly[0], max(safe, key=lambda a: human.value(cell, a))
    raise NoPracticeQuestions("the map has no road next to the water for the practice questions")


def _preference_question(grid: GridMap) -> tuple[Position, int, int]:
    """(cell, the better, the worse of two safe moves of different value) nearest the start."""
    human = SimulatedHuman(grid)
    for cell in _cells_nearest_start(grid):
        safe = sorted(
            (a for a in _moving_actions(grid, cell) if not human.is_unsafe(cell, a)),
            key=lambda a: -human.value(cell, a),
        )
        if len(safe) >= 2 and human.value(cell, safe[0]) != human.value(cell, safe[-1]):
            return cell, safe[0], safe[-1]
    raise NoPracticeQuestions("the map has no cell with two safe moves of different value")
