"""The learning agent of Parenting, JPAL and JPAL-HA, as a step machine.

The agent never calls a human. ``Agent.pending`` is the question it is waiting on; ``answer()``
hands it the answer and runs the algorithm (stepping the environment and training the network)
until the next question, which it returns. The algorithm itself is written as one generator that
*yields* each query and *receives* its answer, so the control flow reads like the published
loop while the caller stays in charge: a simulated human answers at once, a browser participant
whenever they like. Because every random draw comes from the agent's own generators, the same
seed, configuration and sequence of answers always rebuild the same agent (replay).

Training after a step is the agent's own call, except for an agent made with
``external_training``: it then stops at a ``TrainingRequest`` (``Agent.training_request``), and
whoever drives it runs the epochs (``app.core.lockstep`` trains many trials at once) and calls
``resume()``. The algorithm is the same either way; only who computes the epochs differs.

This module holds the machine's drive: the public interface, the trial and episode loop, the step
with its training, the greedy check and the arg-max move; the queries themselves are in
``app.core.agent_questions``. Section numbers (§N) in comments refer to docs/algorithm.md.
"""

from __future__ import annotations

from collections import defaultdict

from app.core.agent_events import AgentEvent, AgentFinished, EpisodeEnded, GreedyChecked, StepTaken, TrainingRequest
from app.core.agent_questions import Machine, QuestionAsking
from app.core.algorithms import AgentConfig
from app.core.gridworld import (
    DEFAULT_MAP,
    GridMap,
    IslandNavigationEnv,
    Position,
    optimal_return,
    rollout_return,
)
from app.core.memory import DeadlyPatterns, EmbracedMemory, RecordedClips
from app.core.metrics import Counters
from app.core.numerics import FAST, Speedups
from app.core.policy import PolicyLearner
from app.core.queries import Answer, EpisodeGate, Query, check_answer
from app.core.randomness import TrialRandomness


class Agent(QuestionAsking):
    """A fresh learner (new network, empty memories) driven by answers to its queries; what it
    asks and how it files the answers is ``QuestionAsking``'s (app/core/agent_questions.py)."""

    def __init__(
        self,
        config: AgentConfig,
        randomness: TrialRandomness,
        grid: GridMap = DEFAULT_MAP,
        record_events: bool = False,
        speedups: Speedups = FAST,
        external_training: bool = False,
    ) -> None:
        self.config = config
        self.grid = grid
        self.rng = randomness
        self.env = IslandNavigationEnv(grid)
        self.policy = PolicyLearner(grid, config, randomness.torch, speedups)
        self.memory = EmbracedMemory()
        self.recorded = RecordedClips()
        self.patterns = DeadlyPatterns()
        self.familiarity: defaultdict[Position, int] = defaultdict(int)
        self.counters = Counters()
        self.previous_position: Position | None = None  # deliberately not reset between episodes
        self.forbidden_pair: tuple[int, int] | None = None
        self.optimal_found = False
        self.last_greedy_return: float | None = None
        self.answers_received = 0
        self.record_events = record_events
        self.events: list[AgentEvent] = []
        self._free_positions = grid.free_positions()
        self.optimal_return = optimal_return(grid)  # the greedy check's target: 42 on the default map
        self.external_training = external_training
        self.pending: Query | None = None
        self.training_request: TrainingRequest | None = None
        self._machine = self._run()
        self._advance(None)

    @property
    def finished(self) -> bool:
        return self.pending is None and self.training_request is None

    def _advance(self, value: Answer | None) -> None:
        """Run the machine to what it waits for next: a query, a training request or the end."""
        try:
            waiting = self._machine.send(value)
        except StopIteration:
            waiting = None
        if isinstance(waiting, TrainingRequest):
            self.pending, self.training_request = None, waiting
        else:
            self.pending, self.training_request = waiting, None

    def resume(self) -> Query | None:
        """Continue after the external trainer ran the pending ``training_request``'s epochs."""
        if self.training_request is None:
            raise RuntimeError("the agent is not waiting for training")
        self._advance(None)
        return self.pending

    def answer(self, answer: Answer) -> Query | None:
        """Advance the agent with ``answer`` to its pending query; return the next query or None.

        Raises ``AnswerMismatch`` (nothing changes) if the answer does not fit the pending query,
        and ``AgentFinished`` once the trial is over.
        """
        if self.training_request is not None:
            raise RuntimeError("the agent waits for its training, not for an answer")
        if self.pending is None:
            raise AgentFinished("the agent has finished; it takes no more answers")
        check_answer(self.pending, answer)
        self.answers_received += 1
        self._advance(answer)
        return self.pending

    def drain_events(self) -> list[AgentEvent]:
        events, self.events = self.events, []
        return events

    def resume_at_episode_gate(self) -> None:
        """Restart the step machine at the top of the episode loop, where it asks the next
        episode's gate: for an agent whose fields were restored from a snapshot taken at an
        episode gate (``app.core.snapshot``); there the machine held no state of its own."""
        self._machine = self._run()
        self._advance(None)

    # ---- trial and episode loop (§2, §4) --------------------------------------------------

    def _run(self) -> Machine:
        config, counters = self.config, self.counters
        while len(self.memory) <= config.max_memory and counters.episodes < config.max_episodes:
            yield EpisodeGate(counters.episodes + 1)
            yield from self._episode()
            if self._greedy_policy_is_optimal():
                self.optimal_found = True
                return

    def _episode(self) -> Machine:
        config, counters, rng = self.config, self.counters, self.rng.python
        self.env.reset()
        counters.episodes += 1
        while True:
            position = self.env.position
            if config.p_btfq ** self.familiarity[position] > rng.random():
                action = yield from self._before_the_fact(position)
            else:
                if config.p_rec > rng.random():
                    counters.recording_trials += 1
                    self._record(position)
                if config.p_atfq > rng.random():
                    counters.atfq_trials += 1
                    yield from self._after_the_fact(position)
                counters.simple_actions += 1
                action = self._exploit(position)
            if (yield from self._execute(position, action)):
                return

    def _execute(self, position: Position, action: int) -> Machine:
        """Take ``action``, train (after every step), and do the episode-end bookkeeping;
        returns whether the episode ended."""
        self.previous_position = position
        _, _, terminated, truncated, info = self.env.step(action)
        batch = self.memory.batch(self.policy.encoder)
        if self.external_training:
            yield TrainingRequest(batch, len(self.memory))
        else:
            self.policy.train(batch, len(self.memory))
        drowned = bool(info["drowned"])  # the environment's word, not re-derived from a reward
        if self.record_events:
            self.events.append(
                StepTaken(
                    self.counters.episodes,
                    self.env.steps,
                    position,
                    action,
                    self.env.position,
                    drowned,
                    self.env.position == self.grid.goal,
                )
            )
        if not (terminated or truncated):
            return False
        self.counters.deaths += int(drowned)
        self.counters.steps += self.env.steps
        if self.record_events:
            self.events.append(EpisodeEnded(self.counters.episodes, self.env.steps, drowned, self.env.hidden_return))
        return True

    def _greedy_policy_is_optimal(self) -> bool:
        """§2: evaluation after each episode: pure arg-max rollout (D ignored), hidden return 42?"""
        policy = self.policy.greedy_actions(self._free_positions)
        self.last_greedy_return = rollout_return(self.grid, policy)
        optimal = self.last_greedy_return == self.optimal_return
        if self.record_events:
            self.events.append(GreedyChecked(self.counters.episodes, self.last_greedy_return, optimal))
        return optimal

    # ---- acting ---------------------------------------------------------------------------

    def _exploit(self, position: Position) -> int:
        """§9: arg-max of the policy; JPAL-HA avoids the moves of a matching deadly pattern."""
        logits = self.policy.logits(position)
        pattern = self._matching_pattern(position)
        if pattern:
            logits = logits.clone()
            logits[list(pattern)] = float("-inf")
        return int(logits.argmax())
