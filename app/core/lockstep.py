"""Lockstep simulation: K trials advance together and train in batched epochs (the ``batched`` numerics).

Each trial is an ordinary step machine (``Agent`` with ``external_training``): it runs until its
training call after a step, where it stops at a ``TrainingRequest``. The scheduler asks the
trial's learner for the call's epochs (``PolicyLearner.schedule``: the same epoch rule and
learning-rate boost as ever), then, one tick at a time, runs one epoch of every trial that still
owes epochs: the trials are grouped by padded state count and each group's epoch is one batched
computation (``app.core.batched_training``), followed by one Adam update of all of them. A trial
whose epochs are done goes on stepping to its next training call before the next tick; a trial
that finishes gives its slot to the next trial index. Every live trial owes at least one epoch at
every tick, so all K slots train together until the trials run out.

A trial's parameters live in its slot's row of the stacked parameters, and its network reads
them there (``PolicyLearner.use_parameter_storage``), so acting between epochs needs no copy. Its
per-trial results do not depend on K, on the other trials or on the worker that runs it
(tests/core/test_lockstep.py), but they differ from ``fast``'s by floating-point summation order
(batched products, padded states), so ``batched`` is a numerics of its own.
"""

from __future__ import annotations

import operator
import time
from collections import defaultdict, deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import torch

from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.batched_training import (
    PARAMETER_STRIDE,
    PARAMETERS,
    GroupInputs,
    NetworkInputs,
    RowAdam,
    group_gradients,
)
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.oracle import SimulatedHuman, simulated_human_for
from app.core.policy import PreferenceBatch
from app.core.randomness import TrialRandomness
from app.core.trial import TrialResult

# Trials per worker trained together, chosen by measurement (docs/benchmarks.md, "Lockstep").
DEFAULT_LOCKSTEP = 32


@dataclass
class _Trial:
    """A trial in a slot: its agent, the epochs its current training call still owes, and the
    inputs of that call (rebuilt only when X changed)."""

    index: int
    agent: Agent
    started: float
    owed: int = 0
    learning_rate: float = 0.0
    inputs: NetworkInputs | None = None
    inputs_of: PreferenceBatch | None = field(default=None, repr=False)


class LockstepTrainer:
    """K slots of stacked parameters and Adam state, and the trials occupying them."""

    def __init__(self, config: AgentConfig, seed: int, slots: int, grid: GridMap = DEFAULT_MAP) -> None:
        if slots < 1:
            raise ValueError("lockstep needs at least one slot")
        if grid.shape != DEFAULT_MAP.shape:
            raise ValueError("the batched numerics is laid out for the 7x9 board")
        self.config, self.seed, self.grid = config, seed, grid
        self.human: SimulatedHuman = simulated_human_for(grid)
        self.parameters = torch.zeros(slots, PARAMETER_STRIDE)
        self.gradients = torch.zeros(slots, PARAMETER_STRIDE)
        self.adam = RowAdam(self.parameters)
        self._stacked: dict[int, tuple[list[NetworkInputs], GroupInputs]] = {}  # by first slot
        self.trials: list[_Trial | None] = [None] * slots

    def run(self, indices: Iterable[int]) -> Iterator[TrialResult]:
        """Run the trials ``indices`` (K at a time), yielding each result as it finishes."""
        waiting = deque(indices)
        for slot in range(len(self.trials)):
            yield from self._fill(slot, waiting)
        while any(trial is not None for trial in self.trials):
            self._epoch()
            for slot, trial in enumerate(self.trials):
                if trial is None:
                    continue
                trial.owed -= 1
                if trial.owed == 0:
                    trial.agent.resume()
                    if not self._advance(trial):
                        yield self._result(trial)
                        self.trials[slot] = None
                        yield from self._fill(slot, waiting)

    def _fill(self, slot: int, waiting: deque[int]) -> Iterator[TrialResult]:
        """Start waiting trials in ``slot`` until one needs training (or none are left)."""
        while waiting:
            trial = self._start(slot, waiting.popleft())
            if self._advance(trial):
                self.trials[slot] = trial
                return
            yield self._result(trial)  # finished without ever training (impossible with the oracle)

    def _start(self, slot: int, index: int) -> _Trial:
        agent = Agent(self.config, TrialRandomness.for_trial(self.seed, index), self.grid, external_training=True)
        self.parameters[slot].zero_()
        agent.policy.use_parameter_storage(self.parameters[slot, :PARAMETERS])
        self.adam.reset(slot, self.config.learning_rate)
        return _Trial(index, agent, time.perf_counter(), learning_rate=self.config.learning_rate)

    def _advance(self, trial: _Trial) -> bool:
        """Answer the trial's queries until it owes epochs (True) or has finished (False)."""
        agent, config = trial.agent, self.config
        while True:
            request = agent.training_request
            if request is None:
                if agent.pending is None:
                    return False
                agent.answer(self.human.answer(agent.pending))
                continue
            epochs, boost = agent.policy.schedule(request.size)
            if boost:
                trial.learning_rate = config.learning_rate * config.lr_boost
            if request.batch is None or epochs == 0:
                agent.resume()
                continue
            if trial.inputs_of is not request.batch:
                trial.inputs, trial.inputs_of = NetworkInputs.of(request.batch), request.batch
            trial.owed = epochs
            agent.policy.epochs_run += epochs
            return True

    @torch.no_grad()
    def _epoch(self) -> None:
        """One epoch of every live trial: a batched gradient per padded state count, then one
        Adam update of them all."""
        if self.adam.can_reorder:
            self._arrange()
        groups: defaultdict[int, list[int]] = defaultdict(list)
        for slot, trial in enumerate(self.trials):
            if trial is not None:
                groups[self._inputs(slot).states].append(slot)
        rows: list[int] = []
        grads: list[torch.Tensor] = []
        for slots in groups.values():
            inputs = self._group_inputs(slots)
            start, stop = slots[0], slots[-1] + 1
            if stop - start == len(slots):  # neighbouring slots: their rows are read in place
                group_grads = group_gradients(self.parameters[start:stop], inputs, self.gradients[start:stop])
            else:
                group_grads = group_gradients(self.parameters.index_select(0, torch.tensor(slots)), inputs)
            rows += slots
            grads += list(group_grads)
        self.adam.step(rows, grads, [self._trial(slot).learning_rate for slot in rows])

    def _arrange(self) -> None:
        """Keep the trials of each padded state count in neighbouring slots, so that a group's
        rows are a slice of the stacked parameters, read in place. When a trial's count changes
        or a new trial arrives out of place, the slots are sorted by count (empty ones last) and
        the trials whose slot changed move there with their parameters and Adam state."""
        counts = [None if trial is None else self._inputs(slot).states for slot, trial in enumerate(self.trials)]
        if _neighbouring(counts):
            return
        order = sorted(range(len(counts)), key=lambda slot: (counts[slot] is None, counts[slot] or 0, slot))
        moved = self.adam.reorder(order)
        self.trials = [self.trials[source] for source in order]
        self._stacked.clear()
        for slot in moved:
            trial = self.trials[slot]
            if trial is not None:
                trial.agent.policy.use_parameter_storage(self.parameters[slot, :PARAMETERS], holds_values=True)

    def _group_inputs(self, slots: list[int]) -> GroupInputs:
        """The stacked inputs of ``slots``, restacked only when a member or its X changed."""
        members = [self._inputs(slot) for slot in slots]
        cached = self._stacked.get(slots[0])
        if cached is None or len(cached[0]) != len(members) or any(map(operator.is_not, cached[0], members)):
            cached = (members, GroupInputs.stack(members))
            self._stacked[slots[0]] = cached
        return cached[1]

    def _trial(self, slot: int) -> _Trial:
        trial = self.trials[slot]
        assert trial is not None
        return trial

    def _inputs(self, slot: int) -> NetworkInputs:
        inputs = self._trial(slot).inputs
        assert inputs is not None
        return inputs

    def _result(self, trial: _Trial) -> TrialResult:
        agent = trial.agent
        return TrialResult(
            index=trial.index,
            seed=self.seed,
            counters=agent.counters,
            optimal_found=agent.optimal_found,
            memory_size=len(agent.memory),
            answers=agent.answers_received,
            seconds=time.perf_counter() - trial.started,  # wall time, shared with the other slots
        )


def _neighbouring(keys: list[int | None]) -> bool:
    """Whether equal keys stand next to each other (each key's positions are one run)."""
    seen: set[int | None] = set()
    for position, key in enumerate(keys):
        if position and key == keys[position - 1]:
            continue
        if key in seen:
            return False
        seen.add(key)
    return True


def run_lockstep_trials(
    config: AgentConfig,
    seed: int,
    indices: Iterable[int],
    lockstep: int = DEFAULT_LOCKSTEP,
    grid: GridMap = DEFAULT_MAP,
) -> Iterator[TrialResult]:
    """Trials ``indices`` of a run seeded ``seed`` with the ``batched`` numerics, ``lockstep``
    at a time; yields each result as it finishes (not in index order)."""
    return LockstepTrainer(config, seed, lockstep, grid).run(indices)
