"""Simulation speed: each optimisation against the straightforward version, then throughput.

    .venv/bin/python benchmarks/simulate.py [--epochs N] [--ladder-trials N] [--trials N]
        [--memory-trials N] [--lockstep-trials N] [--seed S]

Part 0 times one training epoch of each named numerics (exact, fast, lean) at 5, 10 and 17
distinct states, and counts the torch operators it calls; then one lockstep tick of 1, 8 and 16
networks of that state count (``batched×G``: the ``batched`` numerics' group epoch and Adam
update, its time per network, its torch calls per tick; the states are padded to a multiple of 4).
Part 1 (one process, one torch thread) runs the same trials (seed S, indices 0..N-1) with the
numerics switched on one at a time, from ``STRAIGHTFORWARD`` to ``FAST``, then ``LEAN``, and prints seconds per trial,
milliseconds per training epoch (training time / epochs, so different trial lengths do not
blur the comparison) and the speed-ups per epoch against the first rung (straightforward) and
the previous one. ``EXACT`` is the ladder's fourth rung: the numerics of the first release,
bit for bit. Rungs from ``matmul_convolutions`` on change results by floating-point noise, so
their trials can take other paths; hence the per-epoch column.

Part 2 runs ``FAST`` trials through ``run_simulation`` with 1 and 2 worker processes and prints
seconds per trial inside a worker and trials per second of wall time. Part 3 prints the peak
resident memory of one process running trials, as a worker does. Part 4 (``--lockstep-trials``)
runs the same JPAL-HA trials in one process with the default numerics, the lean ones and the ``batched``
numerics at K = 1, 8, 16 and 32 trials in lockstep, and prints the wall seconds per trial, the
epochs per trial and the speed-up against the default numerics measured in the same run
(``--lockstep-trials`` trials per line, at least 4K so that the slots stay full most of the
time: a run's last K trials train in a thinning batch).

Numbers are measured, never asserted; run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import subprocess
import sys
import time
from collections.abc import Callable

import torch

from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.batched_training import PARAMETER_STRIDE, PARAMETERS, GroupInputs, NetworkInputs, RowAdam, group_gradients
from app.core.gridworld import DEFAULT_MAP
from app.core.lockstep import run_lockstep_trials
from app.core.numerics import FAST, LEAN, NUMERICS, Speedups
from app.core.oracle import simulated_human_for
from app.core.policy import PolicyLearner, PreferenceBatch, PreferenceObjective
from app.core.randomness import TrialRandomness
from app.core.trial import run_trial
from app.services.simulation.batches import SimulationPlan, run_simulation

ALGORITHMS = ("parenting", "jpal", "jpal-ha")
# The ladder's first rung: every switch off (one forward pass per entry, autograd, torch's own
# Adam loop). Only the benchmark and the tests compute this way; no session or run is stored with it.
STRAIGHTFORWARD = Speedups(
    distinct_states=False, matmul_convolutions=False, fused_adam=False, direct_adam=False, hand_gradients=False
)
# Each rung switches one more optimisation on; the last one is FAST.
LADDER = ("fused_adam", "distinct_states", "direct_adam", "matmul_convolutions", "hand_gradients")


def ladder() -> list[tuple[str, Speedups]]:
    """(name, numerics) of each rung, from STRAIGHTFORWARD to FAST, then LEAN (FAST's epoch
    recomputed with fewer, allocation-free operations)."""
    rungs = [("straightforward", STRAIGHTFORWARD)]
    for switch in LADDER:
        rungs.append((f"+ {switch}", dataclasses.replace(rungs[-1][1], **{switch: True})))
    assert rungs[-1][1] == FAST, "the ladder must end at FAST"
    rungs.append(("+ lean_epoch (lean)", LEAN))
    return rungs


EPOCH_STATES = (5, 10, 17)
EPOCH_NUMERICS = ("exact", "fast", "lean")


def epoch_runner(numerics: str, states: int, seed: int = 1) -> Callable[[], None]:
    """One training epoch of a fresh JPAL-HA learner on ``states`` distinct states of the
    default map (two entries per state), as the learner runs it."""
    generator = torch.Generator().manual_seed(seed)
    learner = PolicyLearner(DEFAULT_MAP, AgentConfig.for_algorithm("jpal-ha"), generator, NUMERICS[numerics])
    boards, local = learner.encoder.batch(DEFAULT_MAP.free_positions()[:states])
    entries = 2 * states
    first = torch.randint(4, (entries,), generator=generator)
    batch = PreferenceBatch(
        boards, local, torch.arange(entries) % states, first, (first + 1) % 4, torch.rand(entries, generator=generator)
    )
    trained, inputs = learner._training_batch(batch)
    objective = PreferenceObjective(trained)
    computation = learner.computation

    def epoch() -> None:
        computation.set_gradients(inputs, trained.local, objective)
        computation.step()

    return epoch


GROUP_SIZES = (1, 8, 16)


def batched_epoch_runner(networks: int, states: int) -> Callable[[], None]:
    """One lockstep tick of ``networks`` fresh JPAL-HA learners that share a padded state count:
    their batched gradient and Adam update (``app.core.batched_training``), as the trainer runs it."""
    rows = torch.zeros(networks, PARAMETER_STRIDE)
    adam = RowAdam(rows)
    members = []
    for network in range(networks):
        generator = torch.Generator().manual_seed(network + 1)
        learner = PolicyLearner(DEFAULT_MAP, AgentConfig.for_algorithm("jpal-ha"), generator, NUMERICS["fast"])
        rows[network, :PARAMETERS] = torch.cat([p.detach().reshape(-1) for p in learner.network.parameters()])
        adam.reset(network, learner.config.learning_rate)
        boards, local = learner.encoder.batch(DEFAULT_MAP.free_positions()[:states])
        first = torch.randint(4, (2 * states,), generator=generator)
        rates = torch.rand(2 * states, generator=generator)
        batch = PreferenceBatch(boards, local, torch.arange(2 * states) % states, first, (first + 1) % 4, rates)
        members.append(NetworkInputs.of(batch))
    inputs, gradients = GroupInputs.stack(members), torch.zeros_like(rows)
    slots, rates = list(range(networks)), [AgentConfig.for_algorithm("jpal-ha").learning_rate] * networks

    def epoch() -> None:
        adam.step(slots, list(group_gradients(rows, inputs, gradients)), rates)

    return epoch


def torch_operator_calls(epoch: Callable[[], None]) -> int:
    """The torch operators one epoch calls from Python (the profiler's top-level events)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as profiled:
        epoch()
    return sum(1 for event in profiled.events() if event.cpu_parent is None)


def best_epoch_seconds(make_epoch: Callable[[], Callable[[], None]], repeats: int) -> tuple[float, int]:
    """(seconds per epoch of the best of five runs, torch operator calls per epoch).

    Each run trains a fresh network (``make_epoch()``): one network trained on one batch for
    thousands of epochs converges until its gradients and Adam's second moments fall into
    float32's subnormal range, where arithmetic is many times slower; measured here, such a
    network's epoch took twice as long after 2,000 epochs, and stayed flat with
    ``torch.set_flush_denormal(True)``. A trial trains a new network for about 340 epochs over a
    growing batch, so fresh networks are what it sees."""
    runs = []
    for _ in range(5):
        epoch = make_epoch()
        for _ in range(20):  # warm up: workspaces, caches
            epoch()
        started = time.perf_counter()
        for _ in range(repeats):
            epoch()
        runs.append((time.perf_counter() - started) / repeats)
    return min(runs), torch_operator_calls(epoch)


def print_epochs(repeats: int) -> None:
    """Milliseconds per epoch (the best of five runs of ``repeats`` epochs each, so a stray
    interruption does not count) and torch operator calls per epoch, per numerics and state count.
    Epochs run back to back, with warmer caches than inside a trial, where other work runs
    between training calls: parts 1 and 4 measure whole trials."""
    print(f"Part 0: one epoch, {repeats} epochs x 5 runs (best run), 1 torch thread")
    print(f"{'numerics':10} {'states':>6} {'ms/epoch':>9} {'torch calls':>12} {'x vs fast':>10}")
    for states in EPOCH_STATES:
        measured = {
            numerics: best_epoch_seconds(functools.partial(epoch_runner, numerics, states), repeats)
            for numerics in EPOCH_NUMERICS
        }
        for numerics, (seconds, calls) in measured.items():
            ratio = measured["fast"][0] / seconds
            print(f"{numerics:10} {states:>6} {1000 * seconds:>9.3f} {calls:>12} {ratio:>10.2f}", flush=True)
        for networks in GROUP_SIZES:  # per network: a tick's time over the group's size
            tick = functools.partial(batched_epoch_runner, networks, states)
            seconds, calls = best_epoch_seconds(tick, max(1, repeats // networks))
            ratio = measured["fast"][0] * networks / seconds
            name = f"batched×{networks}"
            print(f"{name:10} {states:>6} {1000 * seconds / networks:>9.3f} {calls:>12} {ratio:>10.2f}", flush=True)
    print()


class TrainingClock:
    """Wraps a learner's ``train`` to add up the seconds spent training."""

    def __init__(self, train: Callable[[PreferenceBatch | None, int], int]) -> None:
        self.train = train
        self.seconds = 0.0

    def __call__(self, batch: PreferenceBatch | None, size: int) -> int:
        started = time.perf_counter()
        epochs = self.train(batch, size)
        self.seconds += time.perf_counter() - started
        return epochs


def timed_trials(config: AgentConfig, speedups: Speedups, seed: int, trials: int) -> tuple[float, float]:
    """(seconds per trial, milliseconds per training epoch) over trials 0..trials-1."""
    human = simulated_human_for(DEFAULT_MAP)
    total = training = 0.0
    epochs = 0
    for index in range(trials):
        started = time.perf_counter()
        agent = Agent(config, TrialRandomness.for_trial(seed, index), DEFAULT_MAP, speedups=speedups)
        clock = TrainingClock(agent.policy.train)
        agent.policy.train = clock  # type: ignore[method-assign]
        while agent.pending is not None:
            agent.answer(human.answer(agent.pending))
        total += time.perf_counter() - started
        training += clock.seconds
        epochs += agent.policy.epochs_run
    return total / trials, 1000 * training / max(epochs, 1)


def print_ladder(trials: int, seed: int) -> None:
    print(f"Part 1: {trials} trials per rung, 1 process, 1 torch thread")
    print(f"{'algorithm':10} {'numerics':24} {'s/trial':>8} {'ms/epoch':>9} {'x vs first':>11} {'x vs previous':>14}")
    for algorithm in ALGORITHMS:
        config = AgentConfig.for_algorithm(algorithm)
        first = previous = None
        for name, speedups in ladder():
            per_trial, per_epoch = timed_trials(config, speedups, seed, trials)
            first = first or per_epoch
            step = previous / per_epoch if previous else 1.0
            speedups = f"{first / per_epoch:>11.2f} {step:>14.2f}"
            print(f"{algorithm:10} {name:24} {per_trial:>8.3f} {per_epoch:>9.3f} {speedups}", flush=True)
            previous = per_epoch


def print_throughput(trials: int, seed: int) -> None:
    print(f"\nPart 2: FAST numerics, {trials} trials per line")
    print(f"{'algorithm':10} {'workers':>7} {'s/trial (in worker)':>20} {'trials/s (wall)':>16}")
    for algorithm in ALGORITHMS:
        for workers in (1, 2):
            plan = SimulationPlan(agent=AgentConfig.for_algorithm(algorithm), trials=trials, seed=seed)
            started = time.perf_counter()
            results = run_simulation(plan, workers=workers)
            wall = time.perf_counter() - started
            per_trial = sum(r.seconds for r in results) / len(results)
            print(f"{algorithm:10} {workers:>7} {per_trial:>20.3f} {trials / wall:>16.2f}", flush=True)


# Run in a fresh interpreter: its VmHWM (peak resident memory of this process image, reset by
# exec, unlike getrusage's ru_maxrss, which keeps the forking parent's) is one worker's peak.
WORKER_MEMORY_PROBE = """
import sys, torch
torch.set_num_threads(1)
from app.core.algorithms import AgentConfig
from app.core.trial import run_trial
for index in range(int(sys.argv[2])):
    run_trial(AgentConfig.for_algorithm(sys.argv[1]), int(sys.argv[3]), index)
status = open("/proc/self/status").read()
print(next(line.split()[1] for line in status.splitlines() if line.startswith("VmHWM:")))
"""


def print_worker_memory(trials: int, seed: int) -> None:
    """Peak resident memory of one process running ``trials`` FAST trials, per algorithm (Linux)."""
    print(f"\nPart 3: peak resident memory (VmHWM) of one worker process running {trials} trials")
    for algorithm in ALGORITHMS:
        args = [sys.executable, "-c", WORKER_MEMORY_PROBE, algorithm, str(trials), str(seed)]
        completed = subprocess.run(args, capture_output=True, text=True, check=True)
        print(f"{algorithm:10} {int(completed.stdout.strip()) / 1024:>6.0f} MiB", flush=True)


LOCKSTEP_SIZES = (1, 8, 16, 32)


def print_lockstep(trials: int, seed: int) -> None:
    """Seconds per trial (wall, one process) of the default numerics and of lockstep at each K."""
    config = AgentConfig.for_algorithm("jpal-ha")
    print(f"\nPart 4: JPAL-HA conservative, 1 process, 1 torch thread, seed {seed}")
    print(f"{'numerics':18} {'trials':>6} {'s/trial':>8} {'steps/trial':>12} {'x vs fast':>10}")
    started = time.perf_counter()
    steps = sum(run_trial(config, seed, index).counters.steps for index in range(trials))
    fast = (time.perf_counter() - started) / trials
    print(f"{'fast':18} {trials:>6} {fast:>8.3f} {steps / trials:>12.1f} {1.0:>10.2f}", flush=True)
    started = time.perf_counter()
    steps = sum(run_trial(config, seed, index, speedups=LEAN).counters.steps for index in range(trials))
    lean = (time.perf_counter() - started) / trials
    print(f"{'lean':18} {trials:>6} {lean:>8.3f} {steps / trials:>12.1f} {fast / lean:>10.2f}", flush=True)
    for k in LOCKSTEP_SIZES:
        count = max(trials, 4 * k)
        started = time.perf_counter()
        steps = sum(r.counters.steps for r in run_lockstep_trials(config, seed, range(count), k))
        per_trial = (time.perf_counter() - started) / count
        name = f"batched, K = {k}"
        print(f"{name:18} {count:>6} {per_trial:>8.3f} {steps / count:>12.1f} {fast / per_trial:>10.2f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=200, help="epochs per timed run in part 0 (0 skips it)")
    parser.add_argument("--ladder-trials", type=int, default=10, help="trials per rung in part 1 (0 skips it)")
    parser.add_argument("--trials", type=int, default=40, help="trials per line in part 2 (0 skips it)")
    parser.add_argument("--memory-trials", type=int, default=10, help="trials per process in part 3 (0 skips it)")
    parser.add_argument("--lockstep-trials", type=int, default=32, help="trials per line in part 4 (0 skips it)")
    parser.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args()
    if min(args.epochs, args.ladder_trials, args.trials, args.memory_trials, args.lockstep_trials, args.seed) < 0:
        parser.error("epoch and trial counts and the seed must be non-negative")
    torch.set_num_threads(1)
    if args.epochs:
        print_epochs(args.epochs)
    if args.ladder_trials:
        print_ladder(args.ladder_trials, args.seed)
    if args.trials:
        print_throughput(args.trials, args.seed)
    if args.memory_trials:
        print_worker_memory(args.memory_trials, args.seed)
    if args.lockstep_trials:
        print_lockstep(args.lockstep_trials, args.seed)


if __name__ == "__main__":
    main()
