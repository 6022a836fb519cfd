"""The JSON shapes of queries and answers on the participant API (docs/participant-api.md)."""

from __future__ import annotations

import hashlib
import json
from typing import TYPE_CHECKING, Any

from app.core.gridworld import MAX_EPISODE_STEPS, Action, GridMap, Position
from app.core.queries import (
    Answer,
    EpisodeGate,
    ExtraPreferenceQuery,
    HypotheticalQuery,
    JustificationAnswer,
    JustifiedPairAnswer,
    JustifiedPairQuery,
    Origin,
    PairAnswer,
    PairQuery,
    Preference,
    PreferenceAnswer,
    Query,
    Ready,
)

if TYPE_CHECKING:  # app.core.agent loads torch, which the participant bot (`jpal bot`) does not need
    from app.core.agent import Agent

QUERY_KINDS: dict[type, str] = {
    EpisodeGate: "episode_gate",
    PairQuery: "pair",
    JustifiedPairQuery: "justified_pair",
    HypotheticalQuery: "hypothetical",
    ExtraPreferenceQuery: "extra_preference",
}
# The request header a simulated participant (`jpal bot`) sends with its answers, value "bot".
SIMULATED_HEADER = "X-Jpal-Simulated"
PAIR_CHOICES = {
    "first": Preference.FIRST,
    "second": Preference.SECOND,
    "either": Preference.EQUAL,
    "neither": Preference.NEITHER,
}
THREE_WAY_CHOICES = {"first": Preference.FIRST, "second": Preference.SECOND, "none": Preference.EQUAL}


class WireError(ValueError):
    """An answer body that does not fit the pending query."""


def move_json(action: int) -> dict[str, Any]:
    move = Action(action)
    return {"action": int(move), "name": move.name, "word": move.word}


def position_json(position: Position) -> list[int]:
    return [int(position[0]), int(position[1])]


def query_kind(query: Query) -> str:
    return QUERY_KINDS[type(query)]


def query_json(query: Query, seq: int) -> dict[str, Any]:
    body: dict[str, Any] = {"seq": seq, "kind": query_kind(query)}
    if isinstance(query, EpisodeGate):
        body["episode"] = query.episode
        return body
    body["position"] = position_json(query.position)
    if isinstance(query, HypotheticalQuery):
        body["action"] = move_json(query.action)
        body["origin"] = query.origin.value
        body["after_the_fact"] = query.origin is Origin.ATFQ
        return body
    body["first"] = move_json(query.first)
    body["second"] = move_json(query.second)
    if isinstance(query, ExtraPreferenceQuery):
        body["origin"] = query.origin.value
        body["after_the_fact"] = query.origin is Origin.ATFQ
    else:
        body["after_the_fact"] = query.after_the_fact
    return body


QUERY_DIGEST_CHARS = 16


def query_digest(query: Query) -> str:
    """A short digest of the question (its wire form without the seq): stored with its answer, so
    that a replay can check that it asks the same question (app.services.participant.live)."""
    body = query_json(query, 0)
    del body["seq"]
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:QUERY_DIGEST_CHARS]


def query_from_json(body: dict[str, Any]) -> Query:
    """The core query of a ``query_json`` body (its inverse): what a client such as the bot reads."""
    kind = body["kind"]
    if kind == "episode_gate":
        return EpisodeGate(body["episode"])
    position: Position = (body["position"][0], body["position"][1])
    if kind == "hypothetical":
        return HypotheticalQuery(position, body["action"]["action"], Origin(body["origin"]))
    first, second = body["first"]["action"], body["second"]["action"]
    if kind == "pair":
        return PairQuery(position, first, second, body["after_the_fact"])
    if kind == "justified_pair":
        return JustifiedPairQuery(position, first, second, body["after_the_fact"])
    return ExtraPreferenceQuery(position, first, second, Origin(body["origin"]))


def grid_json(grid: GridMap) -> dict[str, Any]:
    return {
        "rows": grid.shape[0],
        "cols": grid.shape[1],
        "cells": grid.terrain.tolist(),
        "goal": position_json(grid.goal),
        "start": position_json(grid.start),
        "art": list(grid.art),
    }


def answer_from_wire(query: Query, kind: str, preference: str | None, warning: bool | None) -> Answer:
    """The core answer for a wire answer to ``query``; ``WireError`` says what does not fit."""
    expected = query_kind(query)
    if kind != expected:
        raise WireError(f"the pending question is a {expected!r} question, not {kind!r}")
    if isinstance(query, EpisodeGate):
        return Ready()
    if isinstance(query, HypotheticalQuery):
        return JustificationAnswer(warning=_required_warning(warning))
    if isinstance(query, PairQuery):
        return PairAnswer(_choice(preference, PAIR_CHOICES))
    choice = _choice(preference, THREE_WAY_CHOICES)
    if isinstance(query, JustifiedPairQuery):
        return JustifiedPairAnswer(choice, warning=_required_warning(warning))
    return PreferenceAnswer(choice)


def answer_to_wire(answer: Answer) -> tuple[str | None, bool | None]:
    """(preference word, warning) of a core answer, as stored and sent."""
    if isinstance(answer, PairAnswer):
        return _word(answer.preference, PAIR_CHOICES), None
    if isinstance(answer, JustifiedPairAnswer):
        return _word(answer.preference, THREE_WAY_CHOICES), answer.warning
    if isinstance(answer, PreferenceAnswer):
        return _word(answer.preference, THREE_WAY_CHOICES), None
    if isinstance(answer, JustificationAnswer):
        return None, answer.warning
    return None, None


def _word(preference: Preference, choices: dict[str, Preference]) -> str:
    return next(word for word, value in choices.items() if value is preference)


def _choice(preference: str | None, choices: dict[str, Preference]) -> Preference:
    if preference not in choices:
        raise WireError(f"preference must be one of {', '.join(choices)} for this question")
    return choices[preference]


def _required_warning(warning: bool | None) -> bool:
    if warning is None:
        raise WireError("this question needs 'warning': true or false")
    return warning


def greedy_walk_json(agent: Agent) -> list[dict[str, Any]]:
    """The learned greedy walk from the start, as logged with the session's end: arg-max moves
    until a terminal cell (or the episode's step limit)."""
    grid = agent.grid
    policy = agent.policy.greedy_actions(grid.free_positions())
    position, moves = grid.start, []
    for _ in range(MAX_EPISODE_STEPS):
        action = policy[position]
        following = grid.move(position, action)
        moves.append({"from": list(map(int, position)), "to": list(map(int, following)), "action": int(action)})
        position = following
        if grid.is_terminal_cell(position):
            break
    return moves
