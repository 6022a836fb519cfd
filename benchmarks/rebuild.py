"""Rebuild after a restart: how long a JPAL-HA session's agent takes to rebuild from the database.

    .venv/bin/python benchmarks/rebuild.py [--answers 50,100,200] [--map open] [--human safe-moves]
        [--mistakes 0.3] [--seed 1] [--seeds 10] [--every-epochs 300]

Plays JPAL-HA sessions in this process (SessionManager on a SQLite file in a temporary
directory, answer check "accept") as a simulated human who errs with probability ``--mistakes``
(with no mistakes, sessions end after about 40 answers), seed after seed until one reaches the
largest count unfinished. ``--human any`` gives another valid answer to any question;
``--human safe-moves`` errs only in which of two moves it judges safe is better (another
preference of a pair without warning, or of an extra preference question), never about danger:
a participant sees the water but misjudges which path is shorter.

Why a map other than Island Navigation for 200 answers: a JPAL-HA agent asks about at most 6
pairs of moves per cell (docs/algorithm.md 4.1) and a session ends at 50 episodes, so on
Island Navigation's 24 cells a session stores at most about 6 * 24 + 50 answers, and the ones
that come near it are 50-episode sessions of thousands of steps. ``--map open`` (the default)
is a study map of Island Navigation's size (7 x 9, so the same network and numerics) whose 34
inner cells are all road, with water along the sides and start and goal in opposite corners:
sessions there pass 200 answers in about a thousand steps or more. ``--map island`` is the
default map; ``--map wide`` a 7 x 12 one (Island Navigation widened, 37 cells), which another
board shape makes run the published adaptive-pooling network, several times slower an epoch;
any other value is a file of ASCII art, as a study's map field takes it.

At each count it drops the cached agents (as a restart does) and times two rebuilds of the same session:
replaying every stored answer (the first release's way), and what the server does now (the
latest stored snapshot restored, then the answers after it replayed; app/core/snapshot.py).
Both must give the same next question and weights; the script checks that. Then, for the
session that reached every count, the "worst" row: the count up to the largest at which a
rebuild would replay the most epochs after the latest snapshot, timed on the same session played
again to that count. ``--every-epochs`` sets the snapshot gate (the server's
``SNAPSHOT_EVERY_EPOCHS`` by default); it changes when snapshots are taken, never what is computed.
Last, for each of ``--gates``, what that gate would have given over the same session: how many
snapshots, and the most and the mean epochs a rebuild after any answer would replay.
"""

from __future__ import annotations

import argparse
import random
import statistics
import tempfile
import time
from pathlib import Path

import torch

from app.config import Settings
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.oracle import SimulatedHuman
from app.core.snapshot import at_episode_gate
from app.db import sessions as stored_sessions
from app.db import snapshots as stored_snapshots
from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade_to_head
from app.db.models import ParticipantSession
from app.services.participant import AnswerSubmission, SessionManager, hash_token, rebuild
from app.services.participant.snapshots import SNAPSHOT_EVERY_EPOCHS
from app.services.participant.wire import PAIR_CHOICES, THREE_WAY_CHOICES, answer_to_wire, query_from_json
from app.services.studies.form import parse_map

CHOICES = {
    "pair": [{"preference": p} for p in PAIR_CHOICES],
    "extra_preference": [{"preference": p} for p in THREE_WAY_CHOICES],
    "hypothetical": [{"warning": w} for w in (True, False)],
    "justified_pair": [{"preference": p, "warning": w} for p in THREE_WAY_CHOICES for w in (True, False)],
}
SAFE_MOVE_KINDS = ("justified_pair", "extra_preference")  # the questions that compare two moves

# Island Navigation's size with every inner cell road: 34 cells.
OPEN_SEA = """\
#########
WA......W
W.......W
W.......W
W.......W
W......GW
#########"""

# Island Navigation (7 x 9, 24 cells) widened by three columns of road and one of water: 37 cells.
WIDE_ISLAND = """\
############
W....A.....W
WW........WW
WWW.WW.WWWWW
WW........WW
W.......G..W
############"""


class Human:
    """The simulated human of the map, erring with probability ``mistakes`` as ``kind`` says."""

    def __init__(self, grid: GridMap, kind: str, mistakes: float, rng: random.Random) -> None:
        self.oracle = SimulatedHuman(grid)
        self.kind, self.mistakes, self.rng = kind, mistakes, rng

    def wrong_answers(self, query: dict, body: dict) -> list[dict]:
        """The answers this human may give instead of ``body``, the right one."""
        options = [o for o in CHOICES.get(query["kind"], []) if any(body.get(k) != v for k, v in o.items())]
        if self.kind == "safe-moves":
            if query["kind"] not in SAFE_MOVE_KINDS or body.get("warning"):
                return []
            options = [o for o in options if not o.get("warning")]
        return options

    def submission(self, query: dict) -> AnswerSubmission:
        """The simulated human's answer, or with probability ``mistakes`` a wrong one."""
        preference, warning = answer_to_wire(self.oracle.answer(query_from_json(query)))
        body = {"preference": preference, "warning": warning}
        options = self.wrong_answers(query, body)
        if options and self.rng.random() < self.mistakes:
            body = {**body, **self.rng.choice(options)}
        return AnswerSubmission(seq=query["seq"], kind=query["kind"], response_ms=1000, **body)


Trace = dict[int, tuple[int, bool]]  # answers -> (epochs trained, whether at an episode gate)


def play_to(manager: SessionManager, token: str, human: Human, answers: int, trace: Trace) -> bool:
    """Answer until the session has ``answers`` stored; False if it finished before. ``trace``
    gets, after each answer, the epochs trained so far and whether a snapshot could be taken."""
    session_id = session_of(manager, token).id
    manager.state(token)
    while manager._live[session_id].answers_received < answers:
        query = manager.state(token)["query"]
        if query is None:
            return False
        manager.submit(token, human.submission(query))
        agent = manager._live[session_id]
        trace[agent.answers_received] = (agent.policy.epochs_run, at_episode_gate(agent))
    manager._live.snapshots.wait()  # the background snapshot, as a running server would have it
    return True


def session_of(manager: SessionManager, token: str) -> ParticipantSession:
    """The session row, detached."""
    with manager.session_factory() as db:
        row = stored_sessions.session_by_token_hash(db, hash_token(token))
        assert row is not None
        db.expunge(row)
        return row


def time_rebuilds(manager: SessionManager, token: str, repeats: int = 3) -> dict[str, float | int]:
    """Both rebuilds of the session (after dropping the cache), timed and checked equal; the
    server's, short and noisy on a shared machine, ``repeats`` times (the median)."""
    row = session_of(manager, token)
    with manager.session_factory() as db:
        answers = list(stored_sessions.answers_of(db, row.id))
        snapshot_at = stored_snapshots.snapshot_answers(db, row.id)
    manager.forget_all()
    started = time.perf_counter()
    full = rebuild(row, answers)
    full_s = time.perf_counter() - started
    times = []
    for _ in range(repeats):
        manager.forget_all()
        started = time.perf_counter()
        state = manager.state(token)  # what a request after a restart does: read, restore, replay the rest
        times.append(time.perf_counter() - started)
        served = manager._live[row.id]
        same = full.pending == served.pending and all(
            torch.equal(a, b)
            for a, b in zip(full.policy.network.parameters(), served.policy.network.parameters(), strict=True)
        )
        if not same or state["query"] is None:
            raise SystemExit("the two rebuilds differ: a snapshot bug")
    snapshot_s = statistics.median(times)
    snapshot_epochs = manager._live.snapshots._latest.get(row.id, 0) if snapshot_at else 0
    return {
        "answers": len(answers),
        "episodes": full.counters.episodes,
        "steps": full.counters.steps + full.env.steps,
        "full_s": full_s,
        "snapshot_at": snapshot_at or 0,
        "snapshot_s": snapshot_s,
        "epochs": full.policy.epochs_run,
        "replayed_epochs": served.policy.epochs_run - snapshot_epochs,
    }


def map_named(name: str) -> GridMap:
    """The map ``--map`` names: one of the two built in, or a file of ASCII art."""
    if name == "island":
        return DEFAULT_MAP
    built_in = {"open": OPEN_SEA, "wide": WIDE_ISLAND}
    grid = parse_map(built_in[name] if name in built_in else Path(name).read_text(encoding="utf-8"))
    assert grid is not None, "an empty map file"
    return grid


def backlogs(trace: Trace, every_epochs: int) -> tuple[dict[int, int], int]:
    """The epochs a rebuild would replay after each answer of ``trace`` if snapshots were taken
    as the server takes them with ``every_epochs``, and how many it would have taken."""
    latest, taken, backlog = 0, 0, {}
    for answers in sorted(trace):
        epochs, at_gate = trace[answers]
        if at_gate and epochs - latest >= every_epochs:
            latest, taken = epochs, taken + 1
        backlog[answers] = epochs - latest
    return backlog, taken


def print_gates(trace: Trace, gates: str) -> None:
    """For each snapshot gate, the most and the mean epochs a rebuild would replay over the session."""
    print("\n| snapshot gate (epochs) | snapshots taken | most epochs after one (at answer) | mean |")
    print("|---|---|---|---|")
    for every in (int(x) for x in gates.split(",")):
        backlog, taken = backlogs(trace, every)
        worst = max(backlog, key=lambda answers: (backlog[answers], -answers))
        mean = sum(backlog.values()) / len(backlog)
        print(f"| {every} | {taken} | {backlog[worst]} ({worst}) | {mean:.0f} |")


def new_session(manager: SessionManager, grid: GridMap, seed: int, args: argparse.Namespace) -> tuple[str, Human]:
    """A new session of ``seed`` on ``grid`` and its simulated human: the same seed plays the same."""
    token, _ = manager.create_session(algorithm="jpal-ha", seed=seed, answer_check="accept", grid=grid)
    return token, Human(grid, args.human, args.mistakes, random.Random(seed))  # nosec B311 # its mistakes


def print_row(r: dict[str, float | int]) -> None:
    print(
        f"| {r['answers']} | {r['episodes']} | {r['steps']} | {r['epochs']} | {r['full_s']:.2f} "
        f"| {r['snapshot_at']} answers | {r['replayed_epochs']} | {r['snapshot_s']:.2f} |",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--answers", default="50,100,200", help="answer counts to rebuild at, comma-separated")
    parser.add_argument("--map", default="open", help="open, island, wide or a file of ASCII art (see the docstring)")
    parser.add_argument("--human", choices=("safe-moves", "any"), default="safe-moves", help="what the human errs on")
    parser.add_argument("--mistakes", type=float, default=0.3, help="probability of a wrong answer")
    parser.add_argument("--seed", type=int, default=1, help="the first session seed tried")
    parser.add_argument("--seeds", type=int, default=10, help="how many seeds to try at most")
    parser.add_argument("--gates", default="300,100,1", help="snapshot gates to compare over the played session")
    parser.add_argument(
        "--every-epochs", type=int, default=SNAPSHOT_EVERY_EPOCHS, help="the snapshot gate (the server's by default)"
    )
    args = parser.parse_args()
    counts = sorted(int(x) for x in args.answers.split(","))
    grid = map_named(args.map)
    torch.set_num_threads(1)  # as `jpal serve`
    with tempfile.TemporaryDirectory() as data_dir:
        url = Settings(data_dir=Path(data_dir), database_url=None).sqlalchemy_url()
        upgrade_to_head(url)
        engine = make_engine(url)
        manager = SessionManager(make_session_factory(engine))
        rows: list[dict[str, float | int]] = []
        print(
            "| answers | episodes | steps | epochs | full replay (s) | snapshot after "
            "| epochs after it | snapshot + rest (s) |"
        )
        print("|---|---|---|---|---|---|---|---|", flush=True)
        manager._live.snapshots.every_epochs = args.every_epochs
        for seed in range(args.seed, args.seed + args.seeds):
            trace: Trace = {}
            rows = []
            session = new_session(manager, grid, seed, args)
            for count in counts:
                if not play_to(manager, *session, count, trace):
                    break
                rows.append(time_rebuilds(manager, session[0]))
                print_row(rows[-1])
            if len(rows) == len(counts):
                backlog, _ = backlogs(trace, args.every_epochs)
                worst = max(backlog, key=lambda answers: (backlog[answers], -answers))
                print(f"| worst: {worst} | (the most epochs after a snapshot of any count up to {counts[-1]}) |")
                session = new_session(manager, grid, seed, args)  # the same session again, to that count
                play_to(manager, *session, worst, {})
                print_row(time_rebuilds(manager, session[0]))
                print_gates(trace, args.gates)
                print(
                    f"\n(session seed {seed}, map {args.map}, human {args.human}, mistakes {args.mistakes}, "
                    f"snapshots every {args.every_epochs} epochs)"
                )
                break
            print(f"(session seed {seed} finished before {counts[len(rows)]} answers: the next seed)", flush=True)
        else:
            raise SystemExit(f"no session of {args.seeds} seeds reached the largest count")
        engine.dispose()


if __name__ == "__main__":
    main()
