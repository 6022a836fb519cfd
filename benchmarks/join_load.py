"""Join-flood benchmark: many arrivals at a study's entry link at once against `jpal serve`.

    .venv/bin/python benchmarks/join_load.py [--arrivals 300] [--concurrency 30] [--workers 2]
        [--quota N] [--database-url URL]

Starts one real `jpal serve --workers N` on 127.0.0.1 (a SQLite file in a temporary directory, or
the empty database at --database-url, e.g. a throwaway PostgreSQL), creates a study with the
three algorithms (and --quota, if given) in this process, then sends `--arrivals` GET
/join/KEY?PROLIFIC_PID=... requests, `--concurrency` at a time, each with its own id, and then
the same ids again. Prints the join latency p50/p95/max of each pass, the status codes, the
sessions per algorithm (balanced within 1?), and whether the second pass created nothing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import func, select

from app.config import Settings
from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession, Study
from app.services.studies.catalogue import create_study
from app.services.studies.form import StudyForm, validate_study

if __package__:  # imported as benchmarks.join_load (tests/e2e/test_study_entry.py uses its flood)
    from .served import serving
else:  # run as a script: benchmarks/ is on the path
    from served import serving

ALGORITHMS = ["parenting", "jpal", "jpal-ha"]


@dataclass(frozen=True)
class Flood:
    """One pass of arrivals: each request's status code and round trip (ms)."""

    statuses: list[int]
    latencies_ms: list[float]

    def p(self, percentile: float) -> float:
        return float(np.percentile(self.latencies_ms, percentile)) if self.latencies_ms else 0.0


def create_entry_study(database_url: str, name: str, quota: int | None = None) -> tuple[int, str]:
    """A study of the three algorithms without per-session links; returns (id, entry key)."""
    engine = make_engine(database_url)
    try:
        factory = make_session_factory(engine)
        # every arrival of the flood comes from this one machine: no per-client rate (entry_guard)
        form = StudyForm(
            name=name, algorithms=ALGORITHMS, links="0", max_participants=str(quota or ""), entry_rate_limit="none"
        )
        design, _ = validate_study(form)
        study_id, _ = create_study(factory, design, 0, "http://127.0.0.1")
        with factory() as db:
            key = db.scalar(select(Study.entry_key).where(Study.id == study_id))
        assert key is not None
        return study_id, key
    finally:
        engine.dispose()


def flood(base_url: str, key: str, pids: Sequence[str], concurrency: int) -> Flood:
    """GET /join/KEY?PROLIFIC_PID=pid&SESSION_ID=... for each pid, ``concurrency`` at a time (no redirects followed)."""
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    # One connection pool, but a client (a cookie jar) per arrival: each is another browser.
    transport = httpx.HTTPTransport(limits=limits)

    def arrive(pid: str) -> tuple[int, float]:
        client = httpx.Client(base_url=base_url, timeout=60.0, transport=transport)  # not closed: that closes the pool
        started = time.perf_counter()
        try:
            # SESSION_ID as Prolific sends it (one per submission): the same pid again resumes its session
            params = {"PROLIFIC_PID": pid, "STUDY_ID": "bench", "SESSION_ID": f"submission-{pid}"}
            response = client.get(f"/join/{key}", params=params)
            status = response.status_code
        except httpx.HTTPError:
            status = 0  # no answer at all
        return status, (time.perf_counter() - started) * 1000

    try:
        with ThreadPoolExecutor(concurrency) as pool:
            results = list(pool.map(arrive, pids))
    finally:
        transport.close()
    return Flood([status for status, _ in results], [ms for _, ms in results])


def algorithm_counts(database_url: str, study_id: int) -> dict[str, int]:
    engine = make_engine(database_url)
    try:
        with make_session_factory(engine)() as db:
            rows = db.execute(
                select(ParticipantSession.algorithm, func.count())
                .where(ParticipantSession.study_id == study_id)
                .group_by(ParticipantSession.algorithm)
            ).all()
        return {algorithm: count for algorithm, count in rows}
    finally:
        engine.dispose()


def report(name: str, result: Flood) -> None:
    codes = dict(sorted(Counter(result.statuses).items()))
    print(
        f"{name}: {len(result.statuses)} joins, p50 {result.p(50):.0f} ms, p95 {result.p(95):.0f} ms,"
        f" max {max(result.latencies_ms, default=0):.0f} ms; status codes {codes}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--arrivals", type=int, default=300, choices=range(1, 10_001), metavar="1..10000")
    parser.add_argument("--concurrency", type=int, default=30, choices=range(1, 201), metavar="1..200")
    parser.add_argument("--workers", type=int, default=2, choices=range(1, 17), metavar="1..16")
    parser.add_argument("--quota", type=int, default=None, help="maximum participants of the study")
    parser.add_argument("--database-url", help="an empty database for the server (default: SQLite in a temp dir)")
    args = parser.parse_args()
    if args.quota is not None and args.quota < 1:
        parser.error("--quota is at least 1")
    with tempfile.TemporaryDirectory() as data_dir, serving(data_dir, args.workers, args.database_url) as server:
        url = args.database_url or Settings(data_dir=Path(data_dir), database_url=None).sqlalchemy_url()
        study_id, key = create_entry_study(url, "join load", args.quota)
        pids = [f"bench-{i:05d}" for i in range(args.arrivals)]
        first = flood(server.base_url, key, pids, args.concurrency)
        after_first = algorithm_counts(url, study_id)
        again = flood(server.base_url, key, pids, args.concurrency)
        after_again = algorithm_counts(url, study_id)
    report("first arrivals", first)
    report("same ids again", again)
    total = sum(after_first.values())
    expected = min(args.arrivals, args.quota or args.arrivals)
    spread = max(after_first.values(), default=0) - min((after_first.get(a, 0) for a in ALGORITHMS), default=0)
    print(f"sessions: {total} (expected {expected}), per algorithm {after_first}, spread {spread} (<= 1 wanted)")
    print(f"same ids again created {sum(after_again.values()) - total} sessions (0 wanted)")
    server_errors = sum(1 for s in first.statuses + again.statuses if s >= 500 or s == 0)
    print(f"5xx or no answer: {server_errors} (0 wanted)")
    ok = total == expected and spread <= 1 and after_again == after_first and server_errors == 0
    print("OK" if ok else "FAILED")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
