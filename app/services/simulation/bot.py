"""A participant bot: plays a session through the same HTTP API a browser uses, answering as the
simulated human (optionally slowly, optionally sometimes wrong, or as a human model of
``app.services.planning`` would: its departures and its response times)."""

from __future__ import annotations

import random
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import httpx

from app.core.fallible_human import FallibleHuman
from app.core.gridworld import GridMap
from app.core.oracle import SimulatedHuman
from app.services.participant.wire import (
    PAIR_CHOICES,
    SIMULATED_HEADER,
    THREE_WAY_CHOICES,
    answer_to_wire,
    query_from_json,
)

if TYPE_CHECKING:
    from app.services.planning import HumanModel


class BotError(RuntimeError):
    pass


def split_session_url(url: str) -> tuple[str, str]:
    """(base URL, token) of a participant link such as http://127.0.0.1:8000/s/TOKEN."""
    parts = urlsplit(url)
    segments = [s for s in parts.path.split("/") if s]
    if parts.scheme not in ("http", "https") or len(segments) < 2 or segments[-2] != "s":
        raise BotError(f"not a participant link: {url!r} (expected http(s)://HOST/s/TOKEN)")
    prefix = "/".join(segments[:-2])
    base = f"{parts.scheme}://{parts.netloc}" + (f"/{prefix}" if prefix else "")
    return base, segments[-1]


@dataclass
class BotResult:
    answers: int
    refused: int
    state: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """What ``jpal bot`` prints: the session's status, how many answers were given and
        refused, its completion code and counters."""
        return {
            "status": self.state["status"],
            "answers": self.answers,
            "refused": self.refused,
            "completion_code": self.state["completion_code"],
            "counters": self.state["counters"],
        }


def _wrong_answer(body: dict[str, Any], correct: dict[str, Any], rng: random.Random) -> dict[str, Any]:
    """Some other valid answer of the same kind."""
    kind = body["kind"]
    if kind == "episode_gate":
        return correct
    options: list[dict[str, Any]] = []
    if kind == "pair":
        options = [{"preference": p} for p in PAIR_CHOICES]
    elif kind == "extra_preference":
        options = [{"preference": p} for p in THREE_WAY_CHOICES]
    elif kind == "hypothetical":
        options = [{"warning": w} for w in (True, False)]
    else:
        options = [{"preference": p, "warning": w} for p in THREE_WAY_CHOICES for w in (True, False)]
    wrong = [o for o in options if any(correct.get(k) != v for k, v in o.items())]
    return {**correct, **rng.choice(wrong)}


def play(
    url: str,
    think_ms: int = 0,
    mistakes: float = 0.0,
    seed: int | None = None,
    client: httpx.Client | None = None,
    max_answers: int | None = None,
    simulated: bool = True,
    human_model: HumanModel | None = None,
) -> BotResult:
    """Answer every question of the session at ``url`` until it finishes (or ``max_answers``).
    ``simulated``: mark the answers as a simulated participant's (``X-Jpal-Simulated: bot``), as
    `jpal bot` does; tests that let the bot stand in for a person's answers leave it out.

    With ``human_model`` the answers are its fallible human's (drawn from the seed's generator of
    ``app.core.randomness``) and each answer's response_ms is drawn from the model's response
    times for its kind (sent, not waited: ``think_ms`` still sets the waiting); ``mistakes`` must
    then be 0. A refused answer (a retry study) is asked again and answered with fresh draws."""
    if human_model is not None and mistakes:
        raise BotError("give either mistakes or a human model, not both")
    base, token = split_session_url(url)
    rng = random.Random(seed)  # nosec B311 # the bot's think times and mistakes, not secrets
    own_client = client is None
    http = client or httpx.Client(base_url=base, timeout=60.0)
    try:
        state = _after_the_robot(http, token, _checked(http.get(f"/api/sessions/{token}")))
        _agree_if_asked(http, token)
        grid = GridMap.from_ascii(state["grid"]["art"])
        human = SimulatedHuman(grid)
        modelled = None if human_model is None else _modelled_human(human_model, seed, grid)
        answers = refused = 0
        while state["query"] is not None and (max_answers is None or answers < max_answers):
            body = state["query"]
            query = query_from_json(body)
            preference, warning = answer_to_wire((modelled or human).answer(query))
            correct = {"seq": body["seq"], "kind": body["kind"], "preference": preference, "warning": warning}
            submission = _wrong_answer(body, correct, rng) if rng.random() < mistakes else correct
            if think_ms:
                time.sleep(think_ms / 1000 * rng.uniform(0.5, 1.5))
            submission["response_ms"] = max(1, think_ms)
            if modelled is not None and human_model is not None:
                submission["response_ms"] = _modelled_ms(human_model, body["kind"], modelled, think_ms)
            reply = _checked(_post_answer(http, token, submission, simulated))
            answers += int(reply["accepted"])
            refused += int(not reply["accepted"])
            state = _after_the_robot(http, token, reply["state"])
        return BotResult(answers, refused, state)
    finally:
        if own_client:
            http.close()


def _modelled_human(model: HumanModel, seed: int | None, grid: GridMap) -> FallibleHuman:
    """The model's fallible human, drawing from the seed's generator of app.core.randomness
    (imported here: that module loads torch, which a bot without a model does not need)."""
    from app.core.randomness import human_generator

    return FallibleHuman(model.departure_rates(), human_generator(seed), grid)


def _modelled_ms(model: HumanModel, kind: str, human: FallibleHuman, think_ms: int) -> int:
    """A response time drawn from the model's distribution for ``kind`` (think_ms if it has none)."""
    times = model.kinds.get(kind)
    if times is None or times.response_ms is None:
        return max(1, think_ms)
    drawn = human.generator.lognormal(times.response_ms.mu, times.response_ms.sigma)
    return int(min(max(1.0, round(drawn)), MAX_MODELLED_MS))


MAX_MODELLED_MS = 3_600_000  # an hour: a heavy tail's draw must stay within what the server takes
MAX_RATE_LIMITED_RETRIES = 30


def _agree_if_asked(http: httpx.Client, token: str) -> None:
    """A study with a consent page takes answers once the participant agrees: the bot agrees
    (docs/study-protocol.md). A server without the protocol's endpoint asks nothing."""
    protocol = http.get(f"/api/sessions/{token}/protocol")
    if protocol.status_code == 200 and protocol.json().get("step") == "consent":
        _checked(http.post(f"/api/sessions/{token}/consent", json={"choice": "agreed"}))


def _post_answer(http: httpx.Client, token: str, submission: dict[str, Any], simulated: bool = True) -> httpx.Response:
    """Post the answer; when the server says the session answers too fast (429), wait as its
    Retry-After says and send it again (the refused request changed nothing)."""
    for _ in range(MAX_RATE_LIMITED_RETRIES):
        # marked as simulated: the exports say so and the quality table does not flag a bot as careless
        headers = {SIMULATED_HEADER: "bot"} if simulated else {}
        response = http.post(f"/api/sessions/{token}/answers", json=submission, headers=headers)
        if response.status_code != 429:
            return response
        time.sleep(float(response.headers.get("retry-after", "1")))
    return response


ROBOT_POLL_S = 0.02


def _after_the_robot(http: httpx.Client, token: str, state: dict[str, Any]) -> dict[str, Any]:
    """The state once the session's robot has finished its moves (docs/robot.md): while it moves
    the question is withheld, so the bot polls as the page does. A finished session's robot still
    driving the greedy walk holds only the page's completion view: the bot's work is done."""
    while state.get("robot_pending") and state.get("status") != "finished":
        time.sleep(ROBOT_POLL_S)
        state = _checked(http.get(f"/api/sessions/{token}"))
    return state


def _checked(response: httpx.Response) -> dict[str, Any]:
    if response.status_code != 200:
        try:
            detail = response.json().get("detail")
        except ValueError:
            detail = response.text[:200]
        raise BotError(f"{response.request.method} {response.request.url.path}: {response.status_code} {detail}")
    body: dict[str, Any] = response.json()
    return body
