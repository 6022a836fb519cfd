"""Rebuild after a restart: how long a JPAL-HA session's agent takes to rebuild from the database.

    .venv/bin/python benchmarks/rebuild.py [--answers 50,100,200] [--mistakes 0.2] [--seed 1]

Plays JPAL-HA sessions in this process (SessionManager on a SQLite file in a temporary
directory, answer check "accept") as the simulated human who gives another valid answer with
probability ``--mistakes`` (so that sessions run long enough: with none, JPAL-HA sessions end
after about 40 answers), seed after seed until one reaches the largest count unfinished. At each
count it drops the cached agents (as a restart does) and times two rebuilds of the same session:
replaying every stored answer (the first release's way), and what the server does now (the
latest stored snapshot restored, then the answers after it replayed; app/core/snapshot.py).
Both must give the same next question and weights; the script checks that.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from pathlib import Path

import torch

from app.config import Settings
from app.core.oracle import SimulatedHuman
from app.db import sessions as stored_sessions
from app.db import snapshots as stored_snapshots
from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade_to_head
from app.db.models import ParticipantSession
from app.services.participant import AnswerSubmission, SessionManager, hash_token, rebuild
from app.services.wire import PAIR_CHOICES, THREE_WAY_CHOICES, answer_to_wire, query_from_json

CHOICES = {
    "pair": [{"preference": p} for p in PAIR_CHOICES],
    "extra_preference": [{"preference": p} for p in THREE_WAY_CHOICES],
    "hypothetical": [{"warning": w} for w in (True, False)],
    "justified_pair": [{"preference": p, "warning": w} for p in THREE_WAY_CHOICES for w in (True, False)],
}


def submission(query: dict, mistakes: float, rng: random.Random) -> AnswerSubmission:
    """The simulated human's answer, or with probability ``mistakes`` another valid one."""
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(query)))
    body = {"preference": preference, "warning": warning}
    options = [o for o in CHOICES.get(query["kind"], []) if any(body.get(k) != v for k, v in o.items())]
    if options and rng.random() < mistakes:
        body = {**body, **rng.choice(options)}
    return AnswerSubmission(seq=query["seq"], kind=query["kind"], response_ms=1000, **body)


def play_to(manager: SessionManager, token: str, answers: int, mistakes: float, rng: random.Random) -> bool:
    """Answer until the session has ``answers`` stored; False if it finished before."""
    session_id = session_of(manager, token).id
    manager.state(token)
    while manager._live[session_id].answers_received < answers:
        query = manager.state(token)["query"]
        if query is None:
            return False
        manager.submit(token, submission(query, mistakes, rng))
    manager._live.snapshots.wait()  # the background snapshot, as a running server would have it
    return True


def session_of(manager: SessionManager, token: str) -> ParticipantSession:
    """The session row, detached."""
    with manager.session_factory() as db:
        row = stored_sessions.session_by_token_hash(db, hash_token(token))
        assert row is not None
        db.expunge(row)
        return row


def time_rebuilds(manager: SessionManager, token: str) -> dict[str, float | int]:
    """Both rebuilds of the session (after dropping the cache), timed and checked equal."""
    row = session_of(manager, token)
    with manager.session_factory() as db:
        answers = list(stored_sessions.answers_of(db, row.id))
        snapshot_at = stored_snapshots.snapshot_answers(db, row.id)
    manager.forget_all()
    started = time.perf_counter()
    full = rebuild(row, answers)
    full_s = time.perf_counter() - started
    manager.forget_all()
    started = time.perf_counter()
    state = manager.state(token)  # what a request after a restart does: read, restore, replay the rest
    snapshot_s = time.perf_counter() - started
    served = manager._live[row.id]
    same = full.pending == served.pending and all(
        torch.equal(a, b)
        for a, b in zip(full.policy.network.parameters(), served.policy.network.parameters(), strict=True)
    )
    if not same or state["query"] is None:
        raise SystemExit("the two rebuilds differ: a snapshot bug")
    return {
        "answers": len(answers),
        "episodes": full.counters.episodes,
        "steps": full.counters.steps + full.env.steps,
        "full_s": full_s,
        "snapshot_at": snapshot_at or 0,
        "snapshot_s": snapshot_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--answers", default="50,100,200", help="answer counts to rebuild at, comma-separated")
    parser.add_argument("--mistakes", type=float, default=0.2, help="probability of another valid answer")
    parser.add_argument("--seed", type=int, default=1, help="the first session seed tried")
    args = parser.parse_args()
    counts = sorted(int(x) for x in args.answers.split(","))
    torch.set_num_threads(1)  # as `jpal serve`
    with tempfile.TemporaryDirectory() as data_dir:
        url = Settings(data_dir=Path(data_dir), database_url=None).sqlalchemy_url()
        upgrade_to_head(url)
        engine = make_engine(url)
        manager = SessionManager(make_session_factory(engine))
        rows: list[dict[str, float | int]] = []
        print("| answers | episodes | steps | full replay (s) | snapshot after | snapshot + rest (s) |")
        print("|---|---|---|---|---|---|", flush=True)
        for seed in range(args.seed, args.seed + 50):
            token, _ = manager.create_session(algorithm="jpal-ha", seed=seed, answer_check="accept")
            rng = random.Random(seed)  # nosec B311 # the simulated human's mistakes
            rows = []
            for count in counts:
                if not play_to(manager, token, count, args.mistakes, rng):
                    break
                r = time_rebuilds(manager, token)
                rows.append(r)
                print(
                    f"| {r['answers']} | {r['episodes']} | {r['steps']} | {r['full_s']:.2f} "
                    f"| {r['snapshot_at']} answers | {r['snapshot_s']:.2f} |",
                    flush=True,
                )
            if len(rows) == len(counts):
                print(f"\n(session seed {seed}, mistakes {args.mistakes})")
                break
            print(f"(session seed {seed} finished before {counts[len(rows)]} answers: the next seed)", flush=True)
        else:
            raise SystemExit("no session reached the largest count: lower it or raise --mistakes")
        engine.dispose()


if __name__ == "__main__":
    main()
