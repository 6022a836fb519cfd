"""Server time from answer received to next query ready, for JPAL-HA sessions on `jpal serve`.

    .venv/bin/python benchmarks/answer_latency.py [--sessions 4] [--concurrency 1,4] [--seed 1]
        [--numerics fast,lean]

Starts a real `jpal serve` (SQLite file in a temporary directory) and plays whole JPAL-HA
sessions with the participant bot, `--concurrency` of them at a time. For every accepted answer
it records the server's own time for the request (the Server-Timing header: the answer is
validated, the agent trained, everything committed, and the next query built) and the round
trip seen by the client. Prints p50 / p95 / p99 / max per concurrency level, and the server
process's CPU per accepted answer (user + system time from /proc during the level's answers,
divided by their number; Linux only, NaN elsewhere): what an answer costs the machine, whatever
it waits for. ``--numerics`` plays each level once per named numerics (the sessions' rows are
switched to it before their first answer, as if created under that default), one after
another against the same server, so that they compare in one run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from served import Served, serving  # benchmarks/ is on the path: scripts run as files

from app.core.numerics import NUMERICS
from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession
from app.services.simulation.bot import play

LINK_ARGS = ["link", "--algorithm", "jpal-ha", "--study", "latency"]


class TimingClient(httpx.Client):
    """An httpx client that records (server ms, round-trip ms) of every answer POST."""

    def __init__(self, *args: object, samples: list[tuple[float, float]], **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.samples = samples

    def post(self, url: str, **kwargs: object) -> httpx.Response:  # type: ignore[override]
        started = time.perf_counter()
        response = super().post(url, **kwargs)  # type: ignore[arg-type]
        round_trip = (time.perf_counter() - started) * 1000
        server = float(response.headers["server-timing"].split("dur=")[1])
        self.samples.append((server, round_trip))
        return response


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds so far of process ``pid`` (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def switch_numerics(database_url: str, numerics: str) -> None:
    """Give every session not yet answered the named numerics (what a session trains with is on its row)."""
    engine = make_engine(database_url)
    with make_session_factory(engine)() as db, db.begin():
        for row in db.query(ParticipantSession).filter(ParticipantSession.answers_count == 0):
            row.numerics = numerics
    engine.dispose()


def run_level(
    server: Served, sessions: int, concurrency: int, seed: int, numerics: str
) -> tuple[list[tuple[float, float]], float]:
    """The (server ms, round-trip ms) of every answer, and the server's CPU seconds meanwhile."""
    links = [server.jpal(*LINK_ARGS, "--seed", str(seed + i)).strip() for i in range(sessions)]
    if numerics:
        switch_numerics(f"sqlite:///{Path(server.env['JPAL_DATA_DIR']) / 'jpal.sqlite3'}", numerics)
    samples: list[tuple[float, float]] = []
    lock = threading.Lock()

    def worker(chunk: list[str]) -> None:
        local: list[tuple[float, float]] = []
        with TimingClient(base_url=server.base_url, timeout=60, samples=local) as client:
            for link in chunk:
                play(link, client=client)
        with lock:
            samples.extend(local)

    cpu_before = cpu_seconds(server.pid)
    chunks = [links[i::concurrency] for i in range(concurrency)]
    threads = [threading.Thread(target=worker, args=(chunk,)) for chunk in chunks if chunk]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return samples, cpu_seconds(server.pid) - cpu_before


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=4, help="sessions per concurrency level")
    parser.add_argument("--concurrency", default="1,4", help="comma-separated numbers of simultaneous bots")
    parser.add_argument("--seed", type=int, default=1, help="the sessions' seeds are SEED, SEED + 1, ...")
    parser.add_argument(
        "--numerics", default="", help="comma-separated numerics to compare (default: the sessions' own)"
    )
    args = parser.parse_args()
    levels = [int(x) for x in args.concurrency.split(",")]
    numerics_names = args.numerics.split(",") if args.numerics else [""]
    unknown = [name for name in numerics_names if name and name not in NUMERICS]
    if unknown:
        parser.error(f"--numerics: {', '.join(unknown)} is not one of {', '.join(NUMERICS)}")
    with tempfile.TemporaryDirectory() as data_dir, serving(data_dir) as server:
        header = [
            "numerics",
            "bots",
            "answers",
            "server p50",
            "p95",
            "p99",
            "max",
            "round-trip p50",
            "p95",
            "CPU/answer",
        ]
        widths = [8, 4, 8, 11, 8, 8, 8, 15, 8, 11]
        print(" ".join(f"{h:>{w}}" for h, w in zip(header, widths, strict=True)), " (ms)")
        for numerics, concurrency in [(n, c) for n in numerics_names for c in levels]:
            measured, cpu = run_level(server, args.sessions, concurrency, args.seed, numerics)
            samples = np.array(measured)
            server_ms, round_trip = samples[:, 0], samples[:, 1]
            values = [
                *np.percentile(server_ms, [50, 95, 99]),
                server_ms.max(),
                *np.percentile(round_trip, [50, 95]),
                cpu / len(samples) * 1000,
            ]
            cells = [f"{numerics or 'default':>8}", f"{concurrency:>4}", f"{len(samples):>8}"]
            cells += [f"{v:>{w}.1f}" for v, w in zip(values, widths[3:], strict=True)]
            print(" ".join(cells), flush=True)


if __name__ == "__main__":
    main()
