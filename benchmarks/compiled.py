"""The compiled numerics against lean: compile time, one epoch, whole trials.

    .venv/bin/python benchmarks/compiled.py [--epochs N] [--trials N] [--seed S] [--skip-compile]

Part A: the compile time of a cold start (a fresh, empty cache directory) and of a warm one (the
same directory again), each in a new process: ``app.core.compiled_network.warm_up()``, which
compiles or loads every kernel a training call and a greedy forward pass use.
Part B: milliseconds per training epoch at 5, 10 and 17 distinct states (two entries per state),
lean and compiled in the same run, each the best of five runs of N epochs on a fresh network
(``train_epochs(..., 1)``: one epoch per call, as a training call of one epoch runs it), and
one training call of N epochs (how ``PolicyLearner.train`` runs the compiled numerics: one call).
Part C: seconds per trial of N conservative JPAL-HA trials (seed S, indices 0..N-1), compiled
and lean alternating trial by trial in one process with one torch thread, so that a change in
the machine's load falls on both alike; training seconds per trial beside the wall seconds.

Numbers are measured, never asserted; the machine's load average is printed with them.
"""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import torch

from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP
from app.core.numerics import NUMERICS
from app.core.policy import PolicyLearner, PreferenceBatch, PreferenceObjective
from app.core.trial import run_trial

EPOCH_STATES = (5, 10, 17)
# the wall seconds of warm_up(), then the process's CPU seconds in it (the wall time on a loaded
# machine counts other processes' time too)
WARM_UP = (
    "import time; from app.core.compiled_network import warm_up; cpu = time.process_time(); "
    "print(warm_up(), time.process_time() - cpu)"
)


def load() -> str:
    return "load average " + ", ".join(f"{value:.2f}" for value in os.getloadavg())


def compile_seconds(cache: str) -> tuple[float, float]:
    """``warm_up()``'s (wall, CPU) seconds in a new process whose Numba cache is ``cache``."""
    environment = {**os.environ, "JPAL_COMPILED_CACHE": cache}
    environment.pop("NUMBA_CACHE_DIR", None)
    completed = subprocess.run(
        [sys.executable, "-c", WARM_UP], capture_output=True, text=True, check=True, env=environment
    )
    wall, cpu = completed.stdout.strip().splitlines()[-1].split()
    return float(wall), float(cpu)


def print_compile_times() -> None:
    print(f"Part A: compile time in a new process ({load()})")
    with tempfile.TemporaryDirectory() as cache:
        cold = compile_seconds(cache)
        warm = compile_seconds(cache)
    print(f"  cold start (empty cache): {cold[0]:6.2f} s wall, {cold[1]:6.2f} s CPU")
    print(f"  warm start (cached):      {warm[0]:6.2f} s wall, {warm[1]:6.2f} s CPU\n", flush=True)


def learner_and_batch(numerics: str, states: int, seed: int = 1):
    generator = torch.Generator().manual_seed(seed)
    learner = PolicyLearner(DEFAULT_MAP, AgentConfig.for_algorithm("jpal-ha"), generator, NUMERICS[numerics])
    boards, local = learner.encoder.batch(DEFAULT_MAP.free_positions()[:states])
    entries = 2 * states
    first = torch.randint(4, (entries,), generator=generator)
    rates = torch.rand(entries, generator=generator)
    batch = PreferenceBatch(boards, local, torch.arange(entries) % states, first, (first + 1) % 4, rates)
    trained, inputs = learner._training_batch(batch)
    return learner.computation, inputs, trained.local, PreferenceObjective(trained)


def best_seconds(run: Callable[[int], None], epochs: int) -> float:
    """Seconds per epoch, the best of five runs of ``epochs`` epochs each."""
    runs = []
    for _ in range(5):
        run(20)  # warm up: caches, workspaces
        started = time.perf_counter()
        run(epochs)
        runs.append((time.perf_counter() - started) / epochs)
    return min(runs)


def one_epoch_per_call(numerics: str, states: int, epochs: int) -> None:
    computation, inputs, local, objective = learner_and_batch(numerics, states)
    for _ in range(epochs):
        computation.train_epochs(inputs, local, objective, 1)


def one_call(numerics: str, states: int, epochs: int) -> None:
    computation, inputs, local, objective = learner_and_batch(numerics, states)
    computation.train_epochs(inputs, local, objective, epochs)


def print_epochs(epochs: int) -> None:
    print(f"Part B: ms per epoch, best of 5 runs of {epochs} epochs on a fresh network, 1 torch thread ({load()})")
    print(f"{'states':>6} {'lean':>8} {'compiled':>9} {'x':>6} {'compiled, 1 call':>17} {'x':>6}")
    for states in EPOCH_STATES:
        timed = {}
        for name, numerics, run in (
            ("lean", "lean", one_epoch_per_call),
            ("compiled", "compiled", one_epoch_per_call),
            ("one call", "compiled", one_call),
        ):
            # a fresh network per run: trained for long on one batch, a network drifts into subnormals
            timed[name] = best_seconds(functools.partial(run, numerics, states), epochs)
        lean, compiled, single = timed["lean"], timed["compiled"], timed["one call"]
        print(
            f"{states:>6} {1000 * lean:>8.3f} {1000 * compiled:>9.3f} {lean / compiled:>6.2f}"
            f" {1000 * single:>17.3f} {lean / single:>6.2f}",
            flush=True,
        )
    print()


def print_trials(trials: int, seed: int) -> None:
    config = AgentConfig.for_algorithm("jpal-ha")
    print(f"Part C: {trials} conservative JPAL-HA trials each, alternating, 1 process, 1 torch thread, seed {seed}")
    print(f"  before: {load()}")
    wall = {"lean": 0.0, "compiled": 0.0}
    steps = {"lean": 0, "compiled": 0}
    run_trial(config, seed, trials, speedups=NUMERICS["compiled"])  # compile (or load) outside the clock
    for index in range(trials):
        for name in ("compiled", "lean") if index % 2 else ("lean", "compiled"):
            started = time.perf_counter()
            result = run_trial(config, seed, index, speedups=NUMERICS[name])
            wall[name] += time.perf_counter() - started
            steps[name] += result.counters.steps
    print(f"  after:  {load()}")
    print(f"{'numerics':10} {'s/trial':>8} {'steps/trial':>12}")
    for name in ("lean", "compiled"):
        print(f"{name:10} {wall[name] / trials:>8.3f} {steps[name] / trials:>12.1f}")
    print(f"compiled is {wall['lean'] / wall['compiled']:.2f}x lean per trial")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=200, help="epochs per timed run in part B (0 skips it)")
    parser.add_argument("--trials", type=int, default=20, help="trials per numerics in part C (0 skips it)")
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--skip-compile", action="store_true", help="skip part A")
    args = parser.parse_args()
    if min(args.epochs, args.trials, args.seed) < 0:
        parser.error("epoch and trial counts and the seed must be non-negative")
    torch.set_num_threads(1)
    if not args.skip_compile:
        print_compile_times()
    if args.epochs:
        print_epochs(args.epochs)
    if args.trials:
        print_trials(args.trials, args.seed)


if __name__ == "__main__":
    main()
