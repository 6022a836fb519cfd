"""Simulation throughput: seconds per trial and trials per second, per algorithm, 1 and 2 workers.

    .venv/bin/python benchmarks/simulate.py [--trials N] [--seed S]

Prints one line per (algorithm, workers). Numbers are measured on this machine, not asserted.
Run it on an otherwise idle machine: other load on the two cores shows up directly.
"""

from __future__ import annotations

import argparse
import resource
import time

from app.core.algorithms import AgentConfig
from app.services.simulation import SimulationPlan, run_simulation

ALGORITHMS = ("parenting", "jpal", "jpal-ha")


def measure(algorithm: str, trials: int, seed: int, workers: int) -> tuple[float, float]:
    plan = SimulationPlan(agent=AgentConfig.for_algorithm(algorithm), trials=trials, seed=seed)
    started = time.perf_counter()
    results = run_simulation(plan, workers=workers)
    wall = time.perf_counter() - started
    per_trial = sum(r.seconds for r in results) / len(results)
    return per_trial, trials / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args()
    print(f"{'algorithm':10} {'workers':>7} {'s/trial (in worker)':>20} {'trials/s (wall)':>16}")
    for algorithm in ALGORITHMS:
        for workers in (1, 2):
            per_trial, rate = measure(algorithm, args.trials, args.seed, workers)
            print(f"{algorithm:10} {workers:>7} {per_trial:>20.3f} {rate:>16.2f}", flush=True)
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of the main process: {peak_mib:.0f} MiB (workers are separate processes)")


if __name__ == "__main__":
    main()
