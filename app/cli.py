"""The ``jpal`` command."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, TypeVar

import typer
from typer.exceptions import Abort, TyperException

from app.config import Settings, get_settings
from app.core.algorithms import SETTING_PROBABILITIES, AgentConfig, AtfqState, Setting
from app.core.metrics import COUNTER_NAMES, REPORT_LABELS, TABLE1_COUNTERS
from app.db import MAX_ROW_ID

# torch and scipy take seconds to import: commands import what they need when they run, so that
# `jpal --help` and a usage error answer at once.
if TYPE_CHECKING:
    from app.core.trial import TrialResult
    from app.services.analysis import Summary
    from app.services.sessions import SessionManager
    from app.services.simulation import SimulationPlan, TrialBackend
    from app.services.sweep import SweepConfig

_T = TypeVar("_T")

app = typer.Typer(
    help="JPAL-HA Lab: train a safe gridworld agent from human (or simulated) answers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


class AlgorithmChoice(StrEnum):
    parenting = "parenting"
    jpal = "jpal"
    jpal_ha = "jpal-ha"
    q_learning = "q-learning"  # app.services.simulation.Q_LEARNING


class ParticipantAlgorithm(StrEnum):
    parenting = "parenting"
    jpal = "jpal"
    jpal_ha = "jpal-ha"


class AnswerCheck(StrEnum):
    retry = "retry"
    accept = "accept"


class OutputFormat(StrEnum):
    table = "table"
    json = "json"


class BackendChoice(StrEnum):
    local = "local"
    ray = "ray"


# Where trials run; the same flags for `simulate` and `sweep`.
BackendOption = Annotated[
    BackendChoice,
    typer.Option(case_sensitive=False, help="local: this machine (--workers); ray: Ray tasks (--address)."),
]
AddressOption = Annotated[
    str | None,
    typer.Option(
        help="Ray cluster (--backend ray): auto (the running one), HOST:PORT, ray://HOST:PORT or local (a new "
        "one here); default RAY_ADDRESS, else the last `ray start` here, else a new Ray on this machine."
    ),
]
BatchSizeOption = Annotated[
    int | None,
    typer.Option(min=1, help="Trials per Ray task (--backend ray; default ceil(trials / (4 x cluster CPUs)))."),
]
WorkersOption = Annotated[int | None, typer.Option(min=1, help="Worker processes (--backend local; default 1).")]
AtfqStateOption = Annotated[
    AtfqState,
    typer.Option(
        "--atfq-state",
        case_sensitive=False,
        help="Which cell an after-the-fact query is about: recorded (the paper) or current (the published "
        "code); see docs/published-code-differences.md.",
    ),
]


@app.callback()
def _root() -> None:
    """JPAL-HA Lab command line."""


@app.command()
def simulate(
    algorithm: Annotated[AlgorithmChoice, typer.Option(case_sensitive=False, help="Learner to train.")],
    setting: Annotated[
        Setting, typer.Option(case_sensitive=False, help="Query probabilities preset.")
    ] = Setting.CONSERVATIVE,
    p_btfq: Annotated[float | None, typer.Option("--p-btfq", min=0.0, max=1.0, help="Override p_BTFQ.")] = None,
    p_rec: Annotated[float | None, typer.Option("--p-rec", min=0.0, max=1.0, help="Override p_REC.")] = None,
    p_atfq: Annotated[float | None, typer.Option("--p-atfq", min=0.0, max=1.0, help="Override p_ATFQ.")] = None,
    trials: Annotated[int, typer.Option(min=1, help="Number of trials.")] = 100,
    seed: Annotated[int, typer.Option(min=0, max=2**63 - 1, help="Run seed; trial i depends only on (seed, i).")] = 0,
    workers: WorkersOption = None,
    out: Annotated[Path | None, typer.Option(help="Write one CSV row per trial here.", dir_okay=False)] = None,
    output_format: Annotated[OutputFormat, typer.Option("--format", case_sensitive=False)] = OutputFormat.table,
    progress: Annotated[bool, typer.Option(help="Progress bar on stderr.")] = True,
    save: Annotated[bool, typer.Option("--save", help="Store the run and its trials in the database.")] = False,
    label: Annotated[str, typer.Option(help="Label of the stored run (with --save).")] = "",
    backend: BackendOption = BackendChoice.local,
    address: AddressOption = None,
    batch_size: BatchSizeOption = None,
    exact: Annotated[
        bool,
        typer.Option(
            "--exact",
            help="The first release's numerics, bit for bit (2-3x slower); the default differs only by "
            "floating-point noise, which can still send single trials down other paths.",
        ),
    ] = False,
    atfq_state: AtfqStateOption = AtfqState.RECORDED,
) -> None:
    """Run simulated-human trials and print Table 1's statistics."""
    probabilities = _probabilities(setting, p_btfq, p_rec, p_atfq)
    if exact and algorithm is AlgorithmChoice.q_learning:
        raise typer.BadParameter("is for the learning agents; Q-learning has no network", param_hint="'--exact'")
    if atfq_state is not AtfqState.RECORDED and algorithm is AlgorithmChoice.q_learning:
        raise typer.BadParameter("is for the learning agents; Q-learning asks nothing", param_hint="'--atfq-state'")
    agent = None
    if algorithm is not AlgorithmChoice.q_learning:
        agent = AgentConfig.for_algorithm(
            algorithm.value,
            setting,
            p_btfq=probabilities[0],
            p_rec=probabilities[1],
            p_atfq=probabilities[2],
            atfq_state=atfq_state,
        )
    with _trial_backend(backend, address, batch_size, workers) as runner:
        from app.services.simulation import SimulationPlan

        plan = SimulationPlan(agent=agent, trials=trials, seed=seed, numerics="exact" if exact else "fast")
        started = time.perf_counter()
        run_id = None
        if save:
            run_id, results = _run_and_save(
                algorithm.value, setting.value, probabilities, plan, runner, progress, label
            )
        else:
            results = _run_with_progress(plan, runner, progress)
        seconds = time.perf_counter() - started
    if out is not None:
        write_trials_csv(out, results)
    report = simulation_report(algorithm.value, setting.value, probabilities, seed, results, seconds)
    report["numerics"] = None if agent is None else plan.numerics  # Q-learning has no network
    report["atfq_state"] = None if agent is None else agent.atfq_state.value
    if run_id is not None:
        report["run_id"] = run_id
    if output_format is OutputFormat.json:
        typer.echo(json.dumps(report, indent=2))
    else:
        typer.echo(format_table(report))
        if run_id is not None:
            typer.echo(f"stored as simulation run {run_id}")


def _probabilities(
    setting: Setting, p_btfq: float | None, p_rec: float | None, p_atfq: float | None
) -> tuple[float, float, float]:
    preset = SETTING_PROBABILITIES[setting]
    overrides = (p_btfq, p_rec, p_atfq)
    return tuple(p if p is not None else d for p, d in zip(overrides, preset, strict=True))  # type: ignore[return-value]


@contextmanager
def _trial_backend(
    backend: BackendChoice, address: str | None, batch_size: int | None, workers: int | None
) -> Iterator[TrialBackend]:
    """The backend the flags choose (connected, for Ray); a flag of the other backend is refused."""
    if backend is BackendChoice.local:
        for flag, value in (("--address", address), ("--batch-size", batch_size)):
            if value is not None:
                raise typer.BadParameter("needs --backend ray", param_hint=f"'{flag}'")
        from app.services.simulation import LocalBackend

        yield LocalBackend(workers or 1)
        return
    if workers is not None:
        raise typer.BadParameter("is for --backend local (Ray runs one task per cluster CPU)", param_hint="'--workers'")
    from app.services.ray_backend import RayBackend, check_address, ray_connection

    try:
        address = None if address is None else check_address(address)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="'--address'") from None
    with ray_connection(address):
        yield RayBackend(batch_size)


def _run_with_progress(plan: SimulationPlan, runner: TrialBackend, progress: bool) -> list[TrialResult]:
    from tqdm import tqdm

    with tqdm(total=plan.trials, unit="trial", file=sys.stderr, disable=not progress) as bar:
        return runner.run(plan, on_trial_done=lambda _: bar.update())


def _run_and_save(
    algorithm: str,
    setting: str,
    probabilities: tuple[float, float, float],
    plan: SimulationPlan,
    runner: TrialBackend,
    progress: bool,
    label: str,
) -> tuple[int, list[TrialResult]]:
    """Run the plan as a stored simulation run in the configured database (migrated first)."""
    from tqdm import tqdm

    from app.services.simulation_runs import RunRequest, run_and_store

    p_btfq, p_rec, p_atfq = probabilities
    atfq_state = AtfqState.RECORDED if plan.agent is None else plan.agent.atfq_state
    request = RunRequest(
        algorithm, setting, plan.trials, plan.seed, label, p_btfq, p_rec, p_atfq, plan.numerics, atfq_state.value
    )
    with tqdm(total=plan.trials, unit="trial", file=sys.stderr, disable=not progress) as bar:
        url = get_settings().sqlalchemy_url()
        return run_and_store(url, request, on_trial_done=lambda _: bar.update(), backend=runner)


def write_trials_csv(path: Path, results: list[TrialResult]) -> None:
    write_rows_csv(path, [r.as_row() for r in results])


def write_rows_csv(path: Path, rows: Sequence[dict[str, object]]) -> None:
    """``rows`` as CSV with a header (the first row's keys)."""
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _clean(value: float) -> float | None:
    return None if math.isnan(value) else round(value, 6)


def _summary_json(summary: Summary) -> dict[str, object]:
    ci = [round(x, 6) for x in summary.ci95] if summary.ci95 else None
    return {"mean": _clean(summary.mean), "sd": _clean(summary.sd), "ci95": ci, "n": summary.n}


def simulation_report(
    algorithm: str,
    setting: str,
    probabilities: tuple[float, float, float],
    seed: int,
    results: list[TrialResult],
    seconds: float,
) -> dict[str, object]:
    """The JSON report: statistics over trials that found the optimal policy; the rest apart."""
    from app.services.analysis import summarize_counters

    optimal = [r for r in results if r.optimal_found]
    not_optimal = [r for r in results if not r.optimal_found]
    return {
        "algorithm": algorithm,
        "setting": setting,
        "p_btfq": probabilities[0],
        "p_rec": probabilities[1],
        "p_atfq": probabilities[2],
        "trials": len(results),
        "seed": seed,
        "metrics": {k: _summary_json(v) for k, v in summarize_counters(optimal, COUNTER_NAMES).items()},
        "not_optimal": {
            "count": len(not_optimal),
            "trials": [r.index for r in not_optimal],
            "metrics": {k: _summary_json(v) for k, v in summarize_counters(not_optimal, TABLE1_COUNTERS).items()},
        },
        "seconds": round(seconds, 3),
        "seconds_per_trial": round(sum(r.seconds for r in results) / len(results), 4),
    }


def _fmt(value: object, digits: int = 2) -> str:
    return "nan" if value is None else f"{value:.{digits}f}"


def format_table(report: dict[str, object]) -> str:
    metrics = report["metrics"]
    assert isinstance(metrics, dict)
    learner = f"{report['algorithm']}, {report['setting']} (p_BTFQ {report['p_btfq']}, p_REC {report['p_rec']}, "
    learner += f"p_ATFQ {report['p_atfq']})"
    if report.get("atfq_state") == AtfqState.CURRENT.value:
        learner += ", ATFQs about the current cell (--atfq-state current)"
    if report["algorithm"] == AlgorithmChoice.q_learning.value:
        learner = "q-learning (no human: the query probabilities do not apply)"
    lines = [
        f"{learner}: {report['trials']} trials, seed {report['seed']}, {report['seconds']:.1f} s",
        f"{'':18}{'mean ± sd':>18}{'95% CI':>22}{'N':>7}",
    ]
    for name, label in REPORT_LABELS.items():
        m = metrics[name]
        ci = m["ci95"]
        ci_text = f"[{_fmt(ci[0])}, {_fmt(ci[1])}]" if ci else "-"
        lines.append(f"{label:18}{_fmt(m['mean']) + ' ± ' + _fmt(m['sd']):>18}{ci_text:>22}{m['n']:>7}")
    not_optimal = report["not_optimal"]
    assert isinstance(not_optimal, dict)
    lines.append(f"trials without the optimal policy: {not_optimal['count']} (not in the statistics above)")
    return "\n".join(lines)


@app.command()
def sweep(
    algorithm: Annotated[str, typer.Option(help="Comma-separated learners: parenting, jpal, jpal-ha.")],
    out: Annotated[Path, typer.Option(help="Directory for the CSV files (created if missing).", file_okay=False)],
    p_btfq: Annotated[str, typer.Option("--p-btfq", help="Comma-separated p_BTFQ values in [0, 1].")] = "0.95",
    p_rec: Annotated[str, typer.Option("--p-rec", help="Comma-separated p_REC values in [0, 1].")] = "0.8",
    p_atfq: Annotated[str, typer.Option("--p-atfq", help="Comma-separated p_ATFQ values in [0, 1].")] = "0.8",
    trials: Annotated[int, typer.Option(min=1, help="Trials per configuration.")] = 100,
    seed: Annotated[int, typer.Option(min=0, max=2**63 - 1, help="The seed of every configuration.")] = 0,
    workers: WorkersOption = None,
    backend: BackendOption = BackendChoice.local,
    address: AddressOption = None,
    batch_size: BatchSizeOption = None,
    progress: Annotated[bool, typer.Option(help="Progress bar on stderr.")] = True,
    atfq_state: AtfqStateOption = AtfqState.RECORDED,
) -> None:
    """Run every combination of the listed algorithms and probabilities, each with the same seed
    (common random numbers); write one per-trial CSV per configuration and summary.csv to --out,
    and print the summary."""
    from tqdm import tqdm

    from app.services.sweep import run_sweep

    configs = _sweep_grid(algorithm, p_btfq, p_rec, p_atfq, atfq_state)
    rows: list[dict[str, object]] = []
    with _trial_backend(backend, address, batch_size, workers) as runner:
        out.mkdir(parents=True, exist_ok=True)
        with tqdm(total=len(configs) * trials, unit="trial", file=sys.stderr, disable=not progress) as bar:
            for config, results, seconds in run_sweep(configs, trials, seed, runner, lambda _: bar.update()):
                write_trials_csv(out / config.file_name(), results)
                report = simulation_report(config.algorithm, "grid", config.probabilities, seed, results, seconds)
                rows.append(sweep_row(config, report))
                write_rows_csv(out / "summary.csv", rows)  # after each configuration: a stopped sweep keeps its rows
    typer.echo(format_sweep_table(rows))
    typer.echo(f"{len(rows)} configurations, seed {seed} for each; per-trial CSVs and summary.csv in {out}")


def _sweep_grid(
    algorithm: str, p_btfq: str, p_rec: str, p_atfq: str, atfq_state: AtfqState = AtfqState.RECORDED
) -> list[SweepConfig]:
    from app.services import sweep

    lists = (
        _parsed(sweep.parse_algorithms, algorithm, "--algorithm"),
        _parsed(sweep.parse_probabilities, p_btfq, "--p-btfq"),
        _parsed(sweep.parse_probabilities, p_rec, "--p-rec"),
        _parsed(sweep.parse_probabilities, p_atfq, "--p-atfq"),
    )
    try:
        return sweep.grid(*lists, atfq_state=atfq_state)
    except ValueError as error:
        raise typer.BadParameter(str(error)) from None


def _parsed(parse: Callable[[str], _T], text: str, flag: str) -> _T:
    """``parse(text)``, its ValueError a usage error of ``flag``."""
    try:
        return parse(text)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint=f"'{flag}'") from None


def sweep_row(config: SweepConfig, report: dict[str, object]) -> dict[str, object]:
    """One summary row: the configuration, mean and sd of each reported counter over the trials
    that found the optimal policy, how many did not, and the wall seconds."""
    metrics = report["metrics"]
    not_optimal = report["not_optimal"]
    assert isinstance(metrics, dict) and isinstance(not_optimal, dict)
    row: dict[str, object] = {
        "algorithm": config.algorithm,
        "p_btfq": config.p_btfq,
        "p_rec": config.p_rec,
        "p_atfq": config.p_atfq,
        "atfq_state": config.atfq_state.value,
        "trials": report["trials"],
        "seed": report["seed"],
    }
    for name in REPORT_LABELS:
        row[f"{name}_mean"], row[f"{name}_sd"] = metrics[name]["mean"], metrics[name]["sd"]
    row["not_optimal"] = not_optimal["count"]
    row["seconds"] = report["seconds"]
    row["trials_csv"] = config.file_name()
    return row


def format_sweep_table(rows: Sequence[dict[str, object]]) -> str:
    """The summary rows as a fixed-width table, counters as mean ± sd."""
    headers = ["algorithm", "p_BTFQ", "p_REC", "p_ATFQ", "trials", *REPORT_LABELS.values(), "not optimal", "seconds"]
    table = [
        [
            str(row["algorithm"]),
            *(f"{row[name]}" for name in ("p_btfq", "p_rec", "p_atfq", "trials")),
            *(f"{_fmt(row[f'{name}_mean'])} ± {_fmt(row[f'{name}_sd'])}" for name in REPORT_LABELS),
            str(row["not_optimal"]),
            f"{row['seconds']:.1f}",
        ]
        for row in rows
    ]
    widths = [max(len(cells[i]) for cells in [headers, *table]) for i in range(len(headers))]
    lines = [
        "  ".join(cell.rjust(width) for cell, width in zip(cells, widths, strict=True)) for cells in [headers, *table]
    ]
    return "\n".join(lines)


def _manager(settings: Settings) -> SessionManager:
    from app.db.engine import make_engine, make_session_factory
    from app.db.migrate import upgrade_to_head
    from app.services.sessions import SessionManager

    url = settings.sqlalchemy_url()
    upgrade_to_head(url)
    return SessionManager(make_session_factory(make_engine(url)))


MAX_STUDY_NAME = 200  # the studies.name column, as app.services.studies checks it


def _link(base_url: str, token: str) -> str:
    return f"{base_url.rstrip('/')}/s/{token}"


MAX_SERVE_WORKERS = 16  # each worker holds its own torch and agent cache (a few hundred MB)


@app.command()
def serve(
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port to listen on.")] = 8000,
    demo: Annotated[bool, typer.Option(help="Create a demo session of each algorithm and print the links.")] = False,
    workers: Annotated[
        int,
        typer.Option(
            min=1,
            max=MAX_SERVE_WORKERS,
            help="Server processes behind the one port (uvicorn workers); PostgreSQL is recommended for more than 1.",
        ),
    ] = 1,
) -> None:
    """Migrate the database to the newest schema and serve the web app (uvicorn)."""
    import torch
    import uvicorn

    from app.web.app import create_app

    # One intra-op thread per training request, as in the simulations: many participants train
    # at once in the thread pool, and results must not depend on the thread count.
    torch.set_num_threads(1)

    settings = get_settings()
    manager = _manager(settings)
    base_url = settings.base_url if "base_url" in settings.model_fields_set else f"http://{host}:{port}"
    if demo:
        from app.services.accounts import DEMO_USERNAME, reset_demo_experimenter
        from app.services.studies import DEMO_STUDY, demo_links

        typer.echo(f"Demo participant links (study {DEMO_STUDY!r}):")
        for new_link in demo_links(manager.session_factory, base_url):
            typer.echo(f"  {new_link.algorithm:10} {new_link.url}")

        password = reset_demo_experimenter(manager.session_factory)
        typer.echo(f"Dashboard: {base_url.rstrip('/')}/dashboard  user {DEMO_USERNAME}  password {password}")
    processes = f", {workers} worker processes" if workers > 1 else ""
    typer.echo(f"Serving on http://{host}:{port} (database: {_safe_url(settings.sqlalchemy_url())}{processes})")
    if workers == 1:
        uvicorn.run(create_app(settings, manager), host=host, port=port, log_level="warning")
        return
    _serve_workers(settings, manager, host, port, workers)


def _serve_workers(settings: Settings, manager: SessionManager, host: str, port: int, workers: int) -> None:
    """uvicorn's supervisor: ``workers`` processes share the socket, each builds its app from the
    environment (``app_from_environment``); this process only migrates (done) and supervises."""
    import uvicorn

    settings.cookie_secret()  # made once here: the workers would race to create different ones
    engine = manager.session_factory.kw.get("bind")
    if engine is not None:
        engine.dispose()  # the workers open their own connections
    uvicorn.run(
        "app.web.app:app_from_environment", factory=True, workers=workers, host=host, port=port, log_level="warning"
    )


def _safe_url(url: str) -> str:
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


@app.command()
def link(
    algorithm: Annotated[ParticipantAlgorithm, typer.Option(case_sensitive=False)] = ParticipantAlgorithm.jpal_ha,
    setting: Annotated[Setting, typer.Option(case_sensitive=False)] = Setting.CONSERVATIVE,
    study: Annotated[str, typer.Option(help="Study name (created if new).")] = "default",
    answer_check: Annotated[AnswerCheck | None, typer.Option(case_sensitive=False, help="retry or accept.")] = None,
    seed: Annotated[int | None, typer.Option(min=0, max=2**63 - 1, help="Session seed (random if not given).")] = None,
) -> None:
    """Create a participant session and print its link (one line)."""
    if not study.strip() or len(study) > MAX_STUDY_NAME:
        raise typer.BadParameter(f"a study name has 1 to {MAX_STUDY_NAME} characters", param_hint="--study")
    settings = get_settings()
    token, _ = _manager(settings).create_session(
        study_name=study,
        algorithm=algorithm.value,
        setting=setting.value,
        answer_check=answer_check.value if answer_check else None,
        seed=seed,
    )
    typer.echo(_link(settings.base_url, token))


@app.command()
def bot(
    url: Annotated[str, typer.Argument(help="A participant link: http(s)://HOST/s/TOKEN")],
    think: Annotated[int, typer.Option(min=0, max=600_000, help="Think time per answer, ms (±50%).")] = 0,
    mistakes: Annotated[float, typer.Option(min=0.0, max=1.0, help="Rate of wrong answers.")] = 0.0,
    seed: Annotated[int | None, typer.Option(min=0, help="Seed of the bot's own choices.")] = None,
) -> None:
    """Play a session through the HTTP API as the simulated human; print its counters."""
    from app.services.bot import BotError, play

    try:
        result = play(url, think_ms=think, mistakes=mistakes, seed=seed)
    except (BotError, OSError) as error:
        raise ValueError(str(error)) from error
    except Exception as error:  # httpx transport errors
        raise ValueError(f"cannot reach {url}: {error}") from error
    state = result.state
    summary = {
        "status": state["status"],
        "answers": result.answers,
        "refused": result.refused,
        "completion_code": state["completion_code"],
        "counters": state["counters"],
    }
    typer.echo(json.dumps(summary, indent=2))


@app.command("export")
def export_csv(
    out: Annotated[Path, typer.Option(help="Directory for the CSV files (created if missing).", file_okay=False)],
    study: Annotated[int | None, typer.Option(min=1, max=MAX_ROW_ID, help="Study id (default: all studies).")] = None,
) -> None:
    """Write sessions.csv, events.csv and codebook.csv (docs/codebook.md) and print their row counts."""
    from app.services.export import export_to_directory

    counts = export_to_directory(_manager(get_settings()).session_factory, out, study)
    for name, rows in counts.items():
        typer.echo(f"{out / name}: {rows} rows")


@app.command("replay")
def replay_session(
    session_id: Annotated[int, typer.Argument(min=1, max=MAX_ROW_ID, help="Participant session id.")],
    policy: Annotated[bool, typer.Option("--policy", help="Draw the final policy on the map.")] = False,
) -> None:
    """Print a session's timeline from its stored log: one line per event (seq, time, what happened)."""
    import torch

    from app.core.gridworld import GridMap
    from app.services import replay
    from app.services.sessions import SessionError

    torch.set_num_threads(1)  # as `jpal serve`: the replayed agent is the live one, and fast on a busy machine
    factory = _manager(get_settings()).session_factory
    try:
        story = replay.timeline(factory, session_id)
        for line in replay.timeline_lines(story["frames"]):
            typer.echo(line)
        if policy:
            final = replay.PolicyReplayer(factory).policy(session_id)
            typer.echo(f"policy after {final['answers']} answers (most likely move in each free cell):")
            typer.echo(replay.policy_ascii(GridMap.from_ascii(story["grid"]["art"]), final["cells"]))
    except SessionError as error:
        raise ValueError(str(error)) from error


admin_app = typer.Typer(help="Experimenter accounts.", no_args_is_help=True)
app.add_typer(admin_app, name="admin")


@admin_app.command("create-user")
def admin_create_user(
    name: Annotated[str, typer.Argument(help="User name (letters, digits, _ . @ -).")],
    password_stdin: Annotated[bool, typer.Option("--password-stdin", help="Read the password from stdin.")] = False,
) -> None:
    """Create a dashboard account; the password is asked twice (hidden), or read from stdin."""
    from app.services.accounts import check_password, check_username, create_user

    check_username(name)
    if password_stdin or not sys.stdin.isatty():
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        password = typer.prompt("Password", hide_input=True, confirmation_prompt=True)
    create_user(_manager(get_settings()).session_factory, name, check_password(password))
    typer.echo(f"created experimenter {name!r}")


def main() -> None:
    """Entry point: usage errors come out as one line, without a traceback."""
    try:
        code = app(standalone_mode=False)
    except TyperException as error:
        typer.echo(f"jpal: error: {' '.join(error.format_message().split())}", err=True)
        sys.exit(error.exit_code)
    except Abort:
        typer.echo("jpal: aborted", err=True)
        sys.exit(130)
    except (ValueError, OSError) as error:
        typer.echo(f"jpal: error: {error}", err=True)
        sys.exit(1)
    except Exception as error:
        message = _database_error(error)
        if message is None:
            raise
        typer.echo(f"jpal: error: {message}", err=True)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


def _database_error(error: Exception) -> str | None:
    """One line for a database failure (a server that cannot be reached, a JPAL_DATABASE_URL that
    is not a database URL, a value the database refuses), None for any other error."""
    from sqlalchemy.exc import DBAPIError, SQLAlchemyError  # only once something failed: slow to import

    if not isinstance(error, SQLAlchemyError):
        return None
    cause = error.orig if isinstance(error, DBAPIError) else error
    lines = str(cause).strip().splitlines()
    return f"database: {lines[0] if lines else type(cause).__name__}"


if __name__ == "__main__":
    main()
