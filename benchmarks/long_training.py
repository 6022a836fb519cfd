"""Training time across one long JPAL-HA session, per numerics: what flushing subnormals saves.

    .venv/bin/python benchmarks/long_training.py [--numerics lean,lean-ftz] [--map open]
        [--seeds 5] [--mistakes 0.3] [--max-answers 400] [--pairs 2]

Plays, in this process, the session of each seed (the agent and the erring simulated human of
benchmarks/rebuild.py, ``--map`` as there), once per numerics and ``--pairs`` times in
alternation, and prints per session: the answers and epochs (equal across numerics when their
answers agree), the training seconds, and the milliseconds per epoch in blocks of 1000 epochs.
A participant session trains one network for thousands of epochs; a Table 1 trial trains a new
one for about 340, so ``benchmarks/simulate.py`` does not see what this measures. Numbers are
measured, never asserted; run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import random
import time

import torch
from rebuild import Human, map_named  # benchmarks/ is on the path: scripts run as files

from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.numerics import NUMERICS
from app.core.policy import PreferenceBatch
from app.core.randomness import TrialRandomness
from app.services.participant.wire import answer_from_wire, query_json, query_kind

BLOCK = 1000  # epochs per printed block


def play_session(numerics: str, map_name: str, seed: int, mistakes: float, max_answers: int) -> dict[str, object]:
    """One session to its end (or ``max_answers``), its training timed per call."""
    grid = map_named(map_name)
    config = AgentConfig.for_algorithm("jpal-ha")
    agent = Agent(config, TrialRandomness.for_trial(seed, 0), grid, speedups=NUMERICS[numerics])
    human = Human(grid, "safe-moves", mistakes, random.Random(seed))
    calls: list[tuple[int, int, float]] = []  # (epochs before the call, epochs run, seconds)
    train = agent.policy.train

    def timed(batch: PreferenceBatch | None, size: int) -> int:
        before, started = agent.policy.epochs_run, time.perf_counter()
        epochs = train(batch, size)
        calls.append((before, epochs, time.perf_counter() - started))
        return epochs

    agent.policy.train = timed  # type: ignore[method-assign]
    answers = 0
    while agent.pending is not None and answers < max_answers:
        query = agent.pending
        submission = human.submission(query_json(query, answers))
        agent.answer(answer_from_wire(query, query_kind(query), submission.preference, submission.warning))
        answers += 1
    blocks: dict[int, list[float]] = {}
    for before, epochs, seconds in calls:
        block = blocks.setdefault(before // BLOCK, [0, 0.0])
        block[0] += epochs
        block[1] += seconds
    return {
        "answers": answers,
        "epochs": agent.policy.epochs_run,
        "training_s": sum(seconds for _, _, seconds in calls),
        "blocks": [1000 * seconds / epochs for epochs, seconds in blocks.values() if epochs],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--numerics", default="lean,lean-ftz", help="comma-separated numerics to compare")
    parser.add_argument("--map", default="open", help="island, open, wide or a file of ASCII art (as rebuild.py)")
    parser.add_argument("--seeds", default="5", help="comma-separated session seeds")
    parser.add_argument("--mistakes", type=float, default=0.3, help="the human's error rate (as rebuild.py)")
    parser.add_argument("--max-answers", type=int, default=400)
    parser.add_argument("--pairs", type=int, default=2, help="alternating repetitions of every numerics")
    args = parser.parse_args()
    names = args.numerics.split(",")
    unknown = [name for name in names if name not in NUMERICS]
    if unknown:
        parser.error(f"--numerics: {', '.join(unknown)} is not one of {', '.join(NUMERICS)}")
    if not 0 <= args.mistakes <= 1 or args.max_answers < 1 or args.pairs < 1:
        parser.error("--mistakes is in [0, 1]; --max-answers and --pairs are at least 1")
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error(f"--seeds: {args.seeds!r} is not a comma-separated list of integers")
    try:
        map_named(args.map)
    except (OSError, ValueError) as error:
        parser.error(f"--map: {args.map!r} is neither island, open nor wide, nor a readable map file ({error})")
    torch.set_num_threads(1)
    print(f"map {args.map}, mistakes {args.mistakes}, 1 torch thread; ms/epoch per block of {BLOCK} epochs")
    print(f"{'seed':>4} {'numerics':9} {'answers':>7} {'epochs':>7} {'training s':>10}  ms/epoch by block")
    for seed in seeds:
        for _ in range(args.pairs):
            for name in names:
                r = play_session(name, args.map, seed, args.mistakes, args.max_answers)
                blocks = " ".join(f"{ms:.2f}" for ms in r["blocks"])  # type: ignore[attr-defined]
                print(
                    f"{seed:>4} {name:9} {r['answers']:>7} {r['epochs']:>7} {r['training_s']:>10.2f}  {blocks}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
