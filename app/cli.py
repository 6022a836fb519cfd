"""The ``jpal`` command."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from typer.exceptions import Abort, TyperException

from app.config import Settings, get_settings
from app.core.algorithms import SETTING_PROBABILITIES, AgentConfig, Setting
from app.core.metrics import COUNTER_NAMES, REPORT_LABELS, TABLE1_COUNTERS
from app.db import MAX_ROW_ID

# torch and scipy take seconds to import: commands import what they need when they run, so that
# `jpal --help` and a usage error answer at once.
if TYPE_CHECKING:
    from app.core.trial import TrialResult
    from app.services.analysis import Summary
    from app.services.sessions import SessionManager
    from app.services.simulation import SimulationPlan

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
    workers: Annotated[int, typer.Option(min=1, help="Worker processes.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Write one CSV row per trial here.", dir_okay=False)] = None,
    output_format: Annotated[OutputFormat, typer.Option("--format", case_sensitive=False)] = OutputFormat.table,
    progress: Annotated[bool, typer.Option(help="Progress bar on stderr.")] = True,
    save: Annotated[bool, typer.Option("--save", help="Store the run and its trials in the database.")] = False,
    label: Annotated[str, typer.Option(help="Label of the stored run (with --save).")] = "",
) -> None:
    """Run simulated-human trials and print Table 1's statistics."""
    probabilities = _probabilities(setting, p_btfq, p_rec, p_atfq)
    agent = None
    if algorithm is not AlgorithmChoice.q_learning:
        agent = AgentConfig.for_algorithm(
            algorithm.value, setting, p_btfq=probabilities[0], p_rec=probabilities[1], p_atfq=probabilities[2]
        )
    from app.services.simulation import SimulationPlan

    plan = SimulationPlan(agent=agent, trials=trials, seed=seed)
    started = time.perf_counter()
    run_id = None
    if save:
        run_id, results = _run_and_save(algorithm.value, setting.value, probabilities, plan, workers, progress, label)
    else:
        results = _run_with_progress(plan, workers, progress)
    seconds = time.perf_counter() - started
    if out is not None:
        write_trials_csv(out, results)
    report = simulation_report(algorithm.value, setting.value, probabilities, seed, results, seconds)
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


def _run_with_progress(plan: SimulationPlan, workers: int, progress: bool) -> list[TrialResult]:
    from tqdm import tqdm

    with tqdm(total=plan.trials, unit="trial", file=sys.stderr, disable=not progress) as bar:
        from app.services.simulation import run_simulation

        return run_simulation(plan, workers, on_trial_done=lambda _: bar.update())


def _run_and_save(
    algorithm: str,
    setting: str,
    probabilities: tuple[float, float, float],
    plan: SimulationPlan,
    workers: int,
    progress: bool,
    label: str,
) -> tuple[int, list[TrialResult]]:
    """Run the plan as a stored simulation run in the configured database (migrated first)."""
    from tqdm import tqdm

    from app.services.simulation_runs import RunRequest, run_and_store

    p_btfq, p_rec, p_atfq = probabilities
    request = RunRequest(algorithm, setting, plan.trials, plan.seed, label, p_btfq, p_rec, p_atfq)
    with tqdm(total=plan.trials, unit="trial", file=sys.stderr, disable=not progress) as bar:
        return run_and_store(get_settings().sqlalchemy_url(), request, workers, on_trial_done=lambda _: bar.update())


def write_trials_csv(path: Path, results: list[TrialResult]) -> None:
    rows = [r.as_row() for r in results]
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


@app.command()
def serve(
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port to listen on.")] = 8000,
    demo: Annotated[bool, typer.Option(help="Create a demo session of each algorithm and print the links.")] = False,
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
    typer.echo(f"Serving on http://{host}:{port} (database: {_safe_url(settings.sqlalchemy_url())})")
    uvicorn.run(create_app(settings, manager), host=host, port=port, log_level="warning")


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
