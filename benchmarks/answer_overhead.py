"""CPU per answer beyond training: the whole web app in this process, played by the bot.

    .venv/bin/python benchmarks/answer_overhead.py [--sessions 8] [--numerics lean]

Serves the app in this process (FastAPI's TestClient: the middleware, the routes, the services
and a SQLite file in a temporary directory; no uvicorn, no sockets) and plays JPAL-HA sessions
of seeds 1, 2, ... with the participant bot, one after another, without the answer rate limit.
Prints this process's CPU per accepted answer (the bot's side included, the same for any
checkout), the part of it spent in the agent's training (``Agent.answer``, timed by the CPU
clock of the thread that runs it) and the rest: what serving an answer costs beyond the
algorithm. Training is the same computation for the same seeds whatever the serving code, so the
rest compares two checkouts with less noise than the server's total (run one checkout's `app`
with ``PYTHONPATH=CHECKOUT`` from inside it).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from fastapi.testclient import TestClient
from sqlalchemy import update

from app.config import Settings
from app.core.agent import Agent
from app.core.numerics import NUMERICS
from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade_to_head
from app.db.models import ParticipantSession
from app.services.participant import SessionManager
from app.services.simulation.bot import play
from app.web.app import create_app


class TrainingClock:
    """Wraps ``Agent.answer`` to add up the thread CPU it takes (the agent's step and training)."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._answer = Agent.answer

    def install(self) -> None:
        clock, answer = self, self._answer

        def timed(agent: Agent, *args: Any, **kwargs: Any) -> Any:
            started = time.thread_time()
            try:
                return answer(agent, *args, **kwargs)
            finally:
                clock.seconds += time.thread_time() - started

        Agent.answer = timed  # type: ignore[method-assign]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=8, help="sessions to play (seeds 1 to N)")
    parser.add_argument("--numerics", default="lean", choices=sorted(NUMERICS), help="the sessions' numerics")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as `jpal serve`
    clock = TrainingClock()
    clock.install()
    with tempfile.TemporaryDirectory() as data_dir:
        url = f"sqlite:///{Path(data_dir) / 'jpal.sqlite3'}"
        upgrade_to_head(url)
        engine = make_engine(url)
        manager = SessionManager(make_session_factory(engine))
        app = create_app(Settings(data_dir=Path(data_dir), base_url="http://testserver"), manager)
        manager.rate_limit = None  # the bot answers far faster than a person
        warm_up = manager.create_session(algorithm="jpal-ha", seed=0)[0]
        tokens = [manager.create_session(algorithm="jpal-ha", seed=seed)[0] for seed in range(1, args.sessions + 1)]
        with manager.session_factory() as db, db.begin():
            db.execute(update(ParticipantSession).values(numerics=args.numerics))
        with TestClient(app) as client:
            play(f"http://testserver/s/{warm_up}", client=client)  # imports, caches, the first compilations
            clock.seconds, answers, started = 0.0, 0, time.process_time()
            for token in tokens:
                answers += play(f"http://testserver/s/{token}", client=client).answers
            cpu = time.process_time() - started
        engine.dispose()
    per_answer = [cpu / answers * 1000, clock.seconds / answers * 1000, (cpu - clock.seconds) / answers * 1000]
    print(f"{answers} answers; CPU per answer (ms): all {per_answer[0]:.2f}  training {per_answer[1]:.2f}", end="")
    print(f"  the rest {per_answer[2]:.2f}")


if __name__ == "__main__":
    main()
