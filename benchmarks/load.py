"""Load benchmark: many simulated participants with human think times against one `jpal serve`.

    .venv/bin/python benchmarks/load.py [--participants 100] [--seconds 120] [--think 1,3]
        [--workers N] [--database-url URL] [--sessions-per-seat 3]
        [--sweep 50,100,150,200] [--app-dir CHECKOUT]

Starts one real `jpal serve [--workers N]` on 127.0.0.1 (a SQLite file in a temporary directory,
or the empty database at --database-url, e.g. a throwaway PostgreSQL), creates
`--participants` x `--sessions-per-seat` JPAL-HA sessions (what `jpal link` does, in this process:
hundreds of CLI start-ups would take minutes on a small machine), and runs one thread per
participant seat, each with its own httpx client, answering as the simulated human (the
participant bot's logic, app/services/simulation/bot.py) after a think time drawn uniformly from `--think`
seconds, until `--seconds` have passed. A session takes about 40 answers, so when one finishes
the seat's next participant starts a new one: the load stays at `--participants` for the whole
run instead of fading as sessions end. In
parallel GET /health is polled every 100 ms. Prints answers/s, answer latency p50/p95/p99 (client
round trip and the server's own time from the Server-Timing header), the errors (any non-200 or
exception) and the /health p95 under that load, next to the targets, plus how the answers were
spread over the server's worker processes (the X-Jpal-Worker header) and the CPU the server's
processes and this client used.

``--sweep 50,100,150,200`` is the capacity sweep: one run per participant count (each on a
fresh server and database, ``--seconds`` each), then one line per count and the largest count
whose answer p95 stays within the target. ``--app-dir`` serves the app of another checkout (its
``app`` package first on the server's PYTHONPATH; the sessions are still made by this one, so the
two must share the sessions table), so that an older commit is measured in the same run.
``--numerics NAME`` switches the sessions to that numerics before any answer (an older checkout
knows only the names it had: ``fast`` before this release's ``lean``).
"""

from __future__ import annotations

import argparse
import os
import random
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from queue import Empty, SimpleQueue

import httpx
import numpy as np
from served import serving  # benchmarks/ is on the path: scripts run as files

from app.config import Settings
from app.core.gridworld import GridMap
from app.core.numerics import NUMERICS
from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession
from app.services.participant import SessionManager
from app.services.participant.wire import answer_to_wire, query_from_json

TARGETS = {"errors": 0, "answer p95 ms": 150.0, "answer p99 ms": 400.0, "health p95 ms": 50.0}
HEALTH_INTERVAL_S = 0.1
REQUEST_TIMEOUT_S = 30.0


@dataclass
class Samples:
    """Everything measured, shared by the threads (appends are atomic under the GIL)."""

    answers: list[tuple[float, float]] = field(default_factory=list)  # (round trip ms, server ms)
    workers: list[str] = field(default_factory=list)  # which server process answered each
    health: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    finished_sessions: int = 0


def create_tokens(database_url: str, count: int, numerics: str | None = None) -> list[str]:
    """``count`` JPAL-HA sessions in the server's database (as `jpal link --algorithm jpal-ha`),
    switched to ``numerics`` if given (an older checkout's server knows only the names it had)."""
    engine = make_engine(database_url)
    try:
        factory = make_session_factory(engine)
        tokens = [
            SessionManager(factory).create_session(study_name="load", algorithm="jpal-ha")[0] for _ in range(count)
        ]
        if numerics:
            with factory() as db, db.begin():
                for row in db.query(ParticipantSession):
                    row.numerics = numerics
        return tokens
    finally:
        engine.dispose()


def participant(
    base_url: str, tokens: SimpleQueue[str], deadline: float, think: tuple[float, float], seed: int, out: Samples
) -> None:
    """One participant seat: play sessions from ``tokens`` as the simulated human until ``deadline``;
    when a session finishes, a new participant takes the seat with the next token, so that the
    load stays at one active participant per seat for the whole run."""
    rng = random.Random(seed)
    with httpx.Client(base_url=base_url, timeout=REQUEST_TIMEOUT_S) as http:
        while time.monotonic() < deadline:
            try:
                token = tokens.get_nowait()
            except Empty:
                out.errors.append("ran out of prepared sessions: raise --sessions-per-seat")
                return
            if not play_session(http, token, deadline, think, rng, out):
                return


def play_session(
    http: httpx.Client, token: str, deadline: float, think: tuple[float, float], rng: random.Random, out: Samples
) -> bool:
    """Answer one session until its end (True) or ``deadline`` / an error (False)."""
    try:
        state = http.get(f"/api/sessions/{token}").raise_for_status().json()
    except (httpx.HTTPError, ValueError) as error:
        out.errors.append(f"GET state: {error}")
        return False
    human = SimulatedHuman(GridMap.from_ascii(state["grid"]["art"]))
    while state["query"] is not None:
        pause = rng.uniform(*think)
        if time.monotonic() + pause >= deadline:
            return False
        time.sleep(pause)
        next_state = answer_once(http, token, human, state["query"], round(pause * 1000), out)
        if next_state is None:
            return False
        state = next_state
    out.finished_sessions += 1
    return True


def answer_once(
    http: httpx.Client, token: str, human: SimulatedHuman, query: dict, think_ms: int, out: Samples
) -> dict | None:
    """POST the simulated human's answer to ``query``; the next state, or None after an error."""
    preference, warning = answer_to_wire(human.answer(query_from_json(query)))
    body = {"seq": query["seq"], "kind": query["kind"], "preference": preference, "warning": warning}
    body["response_ms"] = think_ms
    started = time.perf_counter()
    try:
        response = http.post(f"/api/sessions/{token}/answers", json=body)
    except httpx.HTTPError as error:
        out.errors.append(f"POST answer: {type(error).__name__}: {error}")
        return None
    round_trip = (time.perf_counter() - started) * 1000
    if response.status_code != 200:
        out.errors.append(f"POST answer: {response.status_code} {response.text[:200]}")
        return None
    server_ms = float(response.headers.get("server-timing", "dur=nan").split("dur=")[1])
    out.answers.append((round_trip, server_ms))
    out.workers.append(response.headers.get("x-jpal-worker", "?"))
    state: dict = response.json()["state"]
    return state


def poll_health(base_url: str, stop: threading.Event, out: Samples) -> None:
    """GET /health every 100 ms until ``stop``; latencies in ms (errors counted)."""
    with httpx.Client(base_url=base_url, timeout=REQUEST_TIMEOUT_S) as http:
        while not stop.is_set():
            started = time.perf_counter()
            try:
                response = http.get("/health")
                if response.status_code != 200:
                    out.errors.append(f"GET /health: {response.status_code}")
            except httpx.HTTPError as error:
                out.errors.append(f"GET /health: {type(error).__name__}: {error}")
            elapsed = time.perf_counter() - started
            out.health.append(elapsed * 1000)
            stop.wait(max(0.0, HEALTH_INTERVAL_S - elapsed))


def run_load(
    base_url: str, participants: int, tokens: list[str], seconds: float, think: tuple[float, float]
) -> tuple[Samples, float]:
    """``participants`` seats plus the health poller; (samples, wall-clock seconds of the run)."""
    pool: SimpleQueue[str] = SimpleQueue()
    for token in tokens:
        pool.put(token)
    out = Samples()
    stop = threading.Event()
    started = time.monotonic()
    deadline = started + seconds
    poller = threading.Thread(target=poll_health, args=(base_url, stop, out), daemon=True)
    workers = [
        threading.Thread(target=participant, args=(base_url, pool, deadline, think, i, out), daemon=True)
        for i in range(participants)
    ]
    poller.start()
    for worker in workers:
        worker.start()
    for worker in workers:  # a participant ends before the deadline unless a request hangs
        worker.join(timeout=max(0.0, deadline - time.monotonic()) + REQUEST_TIMEOUT_S + 5)
    stop.set()
    poller.join(timeout=REQUEST_TIMEOUT_S + 1)
    hung = sum(worker.is_alive() for worker in workers)
    if hung:
        out.errors.append(f"{hung} participants still waiting for a reply at the end")
    return out, time.monotonic() - started


def _stat(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds so far of process ``pid`` and its live children (the uvicorn
    workers); Linux /proc, NaN elsewhere."""
    try:
        pids = [pid] + [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit() and _ppid(int(p.name)) == pid]
        ticks = 0
        for each in pids:
            fields = _stat(each)
            ticks += int(fields[11]) + int(fields[12])
    except OSError:
        return float("nan")
    return ticks / os.sysconf("SC_CLK_TCK")


def _ppid(pid: int) -> int:
    try:
        return int(_stat(pid)[1])
    except (OSError, IndexError, ValueError):
        return -1


@dataclass(frozen=True)
class Point:
    """One run's summary, a line of the capacity sweep."""

    participants: int
    answers_per_s: float
    p50: float
    p95: float
    p99: float
    server_cores: float
    cpu_ms_per_answer: float
    errors: int


def summary(out: Samples, elapsed: float, participants: int, cpu: tuple[float, float]) -> Point:
    answers = np.array(out.answers) if out.answers else np.full((1, 2), np.nan)
    p50, p95, p99 = np.percentile(answers[:, 0], [50, 95, 99])
    per_answer = cpu[0] / len(out.answers) * 1000 if out.answers else float("nan")
    rate = len(out.answers) / elapsed
    return Point(participants, rate, p50, p95, p99, cpu[0] / elapsed, per_answer, len(out.errors))


def report(out: Samples, elapsed: float, participants: int, cpu: tuple[float, float]) -> None:
    """Print the measured numbers and the targets as a Markdown table; ``cpu`` = (server, client)
    CPU seconds during the run."""
    answers = np.array(out.answers) if out.answers else np.full((1, 2), np.nan)
    round_trip = np.percentile(answers[:, 0], [50, 95, 99])
    server = np.percentile(answers[:, 1], [50, 95, 99])
    health_p95 = float(np.percentile(out.health, 95)) if out.health else float("nan")
    print(f"{participants} participants, {elapsed:.0f} s, {len(out.answers)} answers accepted,")
    print(f"{out.finished_sessions} sessions finished, {len(out.health)} /health polls,")
    print(f"CPU: server {cpu[0] / elapsed:.2f} cores, load client {cpu[1] / elapsed:.2f} cores (of {os.cpu_count()})")
    if out.answers:
        print(f"server CPU per answer: {cpu[0] / len(out.answers) * 1000:.1f} ms")
    spread = sorted(Counter(out.workers).values(), reverse=True)
    print(f"answers per server worker: {spread}\n")
    print("| measure | measured | target | met |")
    print("|---|---|---|---|")
    print(f"| answers/s | {len(out.answers) / elapsed:.1f} | | |")
    rows = [
        ("answer round trip p50 (ms)", round_trip[0], None),
        ("answer round trip p95 (ms)", round_trip[1], TARGETS["answer p95 ms"]),
        ("answer round trip p99 (ms)", round_trip[2], TARGETS["answer p99 ms"]),
        ("answer server time p50 (ms)", server[0], None),
        ("answer server time p95 (ms)", server[1], None),
        ("answer server time p99 (ms)", server[2], None),
        ("errors (non-200 or exception)", len(out.errors), TARGETS["errors"]),
        ("/health p95 under load (ms)", health_p95, TARGETS["health p95 ms"]),
    ]
    for name, value, target in rows:
        shown = f"{value:.0f}" if name.startswith("errors") else f"{value:.1f}"
        if target is None:
            print(f"| {name} | {shown} | | |")
        else:
            sign = "0" if name.startswith("errors") else f"≤ {target:.0f}"
            print(f"| {name} | {shown} | {sign} | {'yes' if value <= target else 'NO'} |")
    for error in out.errors[:10]:
        print("error:", error)


def measure(args: argparse.Namespace, participants: int, think: tuple[float, float]) -> Point:
    """One run on a fresh server and database: print its report, return its summary."""
    with (
        tempfile.TemporaryDirectory() as data_dir,
        serving(data_dir, args.workers, args.database_url, args.app_dir) as server,
    ):
        url = args.database_url or Settings(data_dir=Path(data_dir), database_url=None).sqlalchemy_url()
        tokens = create_tokens(url, participants * args.sessions_per_seat, args.numerics)
        server_cpu, client_cpu = cpu_seconds(server.pid), time.process_time()
        out, elapsed = run_load(server.base_url, participants, tokens, args.seconds, think)
        cpu = (cpu_seconds(server.pid) - server_cpu, time.process_time() - client_cpu)
        report(out, elapsed, participants, cpu)
        return summary(out, elapsed, participants, cpu)


def report_sweep(points: list[Point]) -> None:
    """The capacity sweep's table and the largest count within the p95 target (and no errors)."""
    target = TARGETS["answer p95 ms"]
    print(f"\ncapacity sweep ({points[0].participants}..{points[-1].participants} participants)\n")
    print("| participants | answers/s | p50 (ms) | p95 (ms) | p99 (ms) | server cores | CPU/answer (ms) | errors |")
    print("|---|---|---|---|---|---|---|---|")
    for p in points:
        print(
            f"| {p.participants} | {p.answers_per_s:.1f} | {p.p50:.1f} | {p.p95:.1f} | {p.p99:.1f} "
            f"| {p.server_cores:.2f} | {p.cpu_ms_per_answer:.1f} | {p.errors} |"
        )
    within = [p.participants for p in points if p.p95 <= target and p.errors == 0]
    print(f"\nlargest count with answer p95 <= {target:.0f} ms: {max(within) if within else 'none'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--participants", type=int, default=100, choices=range(1, 501), metavar="1..500")
    parser.add_argument("--seconds", type=float, default=120.0, help="duration of the load (at most 900)")
    parser.add_argument("--think", default="1,3", help="think time range in seconds, MIN,MAX")
    parser.add_argument("--workers", type=int, default=1, choices=range(1, 17), metavar="1..16")
    parser.add_argument(
        "--sessions-per-seat",
        type=int,
        default=3,
        choices=range(1, 21),
        metavar="1..20",
        help="sessions prepared per participant seat (a seat starts the next when one finishes)",
    )
    parser.add_argument("--database-url", help="an empty database for the server (default: SQLite in a temp dir)")
    parser.add_argument("--sweep", help="participant counts, e.g. 50,100,150,200: one run each (--participants unused)")
    parser.add_argument("--app-dir", help="serve the app package of this checkout (e.g. an older commit's worktree)")
    parser.add_argument(
        "--numerics",
        choices=list(NUMERICS),
        help="the sessions' numerics (default: what new sessions get; fast for --app-dir)",
    )
    args = parser.parse_args()
    think_min, think_max = (float(x) for x in args.think.split(","))
    if not 0 < args.seconds <= 900 or not 0 <= think_min <= think_max:
        parser.error("--seconds must be in (0, 900] and --think MIN,MAX with 0 <= MIN <= MAX")
    counts = [args.participants]
    if args.sweep:
        try:
            counts = sorted(int(x) for x in args.sweep.split(","))
        except ValueError:
            parser.error("--sweep takes participant counts separated by commas, e.g. 50,100,150,200")
        if args.database_url or not all(1 <= c <= 500 for c in counts):
            parser.error("--sweep takes counts in 1..500 and needs a fresh SQLite per run (no --database-url)")
    if args.app_dir and not (Path(args.app_dir) / "app" / "__init__.py").is_file():
        parser.error(f"--app-dir {args.app_dir}: no app package there")
    points = []
    for count in counts:
        if args.sweep:
            print(f"\n## {count} participants\n", flush=True)
        points.append(measure(args, count, (think_min, think_max)))
    if args.sweep:
        report_sweep(points)


if __name__ == "__main__":
    main()
