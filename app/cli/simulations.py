"""``jpal simulate`` and ``jpal sweep``: simulated-human trials on this machine or on Ray.

The reports they print and write are built in ``app.services.analysis.reports``.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, TypeVar

import typer

from app.core.algorithms import (
    Q_LEARNING,
    SIMULATED_ALGORITHMS,
    AgentConfig,
    AtfqState,
    Setting,
    setting_probabilities,
)
from app.db import MAX_SEED

# torch and scipy take seconds to import, pydantic (app.config) a tenth: commands import what they
# need when they run, so that `jpal --help` and a usage error answer at once.
if TYPE_CHECKING:
    from app.core.fallible_human import DepartureRates
    from app.core.trial import TrialResult
    from app.services.simulation import SimulationPlan, SweepConfig, TrialBackend

_T = TypeVar("_T")


# The choices of --algorithm, made from the one list of them (the type ignore: mypy cannot list
# the members of an enum made from a variable).
SimulatedAlgorithm = StrEnum("SimulatedAlgorithm", {name: name for name in SIMULATED_ALGORITHMS})  # type: ignore[misc]


class OutputFormat(StrEnum):
    table = "table"
    json = "json"


class NumericsChoice(StrEnum):
    """The per-learner numerics a run can name (``app.core.numerics.NUMERICS``; spelled out here so
    that parsing the flags imports no torch; tests/cli checks the two lists agree)."""

    fast = "fast"
    exact = "exact"
    lean = "lean"
    lean_ftz = "lean-ftz"
    compiled = "compiled"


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
LockstepOption = Annotated[
    int | None,
    typer.Option(
        "--lockstep",
        min=1,
        metavar="K",
        help="Train K trials per worker together (the batched numerics: a trial's result does not depend "
        "on K or on its batch, but differs from the default's by floating-point noise); see docs/simulating.md.",
    ),
]
HumanModelOption = Annotated[
    Path | None,
    typer.Option(
        "--human-model",
        dir_okay=False,
        help="Answer with this human model's fallible human (jpal fit-human) instead of the perfect oracle; "
        "trial i's answers still depend only on (seed, i). See docs/planning.md.",
    ),
]


class AnswerCheckChoice(StrEnum):
    """What the study does with an answer the oracle disagrees with (as a study's answer check)."""

    accept = "accept"
    retry = "retry"


AnswerCheckOption = Annotated[
    AnswerCheckChoice,
    typer.Option(
        "--answer-check",
        case_sensitive=False,
        help="With --human-model: accept its departing answers, or retry (refuse them and ask again, "
        "as a study with answer check retry).",
    ),
]
AtfqStateOption = Annotated[
    AtfqState,
    typer.Option(
        "--atfq-state",
        case_sensitive=False,
        help="Which cell an after-the-fact query is about: recorded (the paper) or current (the published "
        "code); see docs/published-code-differences.md.",
    ),
]


def simulate(
    algorithm: Annotated[SimulatedAlgorithm, typer.Option(case_sensitive=False, help="Learner to train.")],
    setting: Annotated[
        Setting, typer.Option(case_sensitive=False, help="Query probabilities preset.")
    ] = Setting.CONSERVATIVE,
    p_btfq: Annotated[float | None, typer.Option("--p-btfq", min=0.0, max=1.0, help="Override p_BTFQ.")] = None,
    p_rec: Annotated[float | None, typer.Option("--p-rec", min=0.0, max=1.0, help="Override p_REC.")] = None,
    p_atfq: Annotated[float | None, typer.Option("--p-atfq", min=0.0, max=1.0, help="Override p_ATFQ.")] = None,
    trials: Annotated[int, typer.Option(min=1, help="Number of trials.")] = 100,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="Run seed; trial i depends only on (seed, i).")] = 0,
    workers: WorkersOption = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Write one CSV row per trial here, and the run's metadata (numerics, seed, app version, machine "
            "signature) beside it as FILE.meta.json.",
            dir_okay=False,
        ),
    ] = None,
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
    lockstep: LockstepOption = None,
    numerics: Annotated[
        NumericsChoice | None,
        typer.Option(
            "--numerics",
            case_sensitive=False,
            help="How the network computes: lean-ftz (the default: lean with subnormals flushed to zero while "
            "training, results/lean-ftz), fast (results/table1), exact (as --exact), lean (fewer, "
            "allocation-free operations per epoch, results/lean) or compiled (the lean epoch compiled by Numba, "
            "the compiled extra); see docs/simulating.md.",
        ),
    ] = None,
    human_model: HumanModelOption = None,
    answer_check: AnswerCheckOption = AnswerCheckChoice.accept,
) -> None:
    """Run simulated-human trials and print Table 1's statistics."""
    learner = algorithm.value
    human = _human_rates(human_model, answer_check, learner == Q_LEARNING, lockstep)
    if human is not None and save:
        # a stored run records no human model: its trials would pass for the oracle's
        raise typer.BadParameter(
            "cannot be stored with --save (a stored run is the oracle's)", param_hint="'--human-model'"
        )
    probabilities = setting_probabilities(setting, p_btfq, p_rec, p_atfq)
    if exact and learner == Q_LEARNING:
        raise typer.BadParameter("is for the learning agents; Q-learning has no network", param_hint="'--exact'")
    numerics_name = _named_numerics(exact, numerics, learner)
    _check_lockstep(lockstep, learner, backend, exact or numerics is not None)
    if atfq_state is not AtfqState.RECORDED and learner == Q_LEARNING:
        raise typer.BadParameter("is for the learning agents; Q-learning asks nothing", param_hint="'--atfq-state'")
    agent = None
    if learner != Q_LEARNING:
        agent = AgentConfig.for_algorithm(
            learner,
            setting,
            p_btfq=probabilities[0],
            p_rec=probabilities[1],
            p_atfq=probabilities[2],
            atfq_state=atfq_state,
        )
    with _trial_backend(backend, address, batch_size, workers) as runner:
        from app.services.simulation import SimulationPlan

        numerics_name, slots = _numerics(numerics_name, lockstep)
        plan = SimulationPlan(
            agent=agent,
            trials=trials,
            seed=seed,
            numerics=numerics_name,
            lockstep=slots,
            human=human,
            retry=answer_check is AnswerCheckChoice.retry,
        )
        started = time.perf_counter()
        run_id = None
        if save:
            run_id, results = _run_and_save(learner, setting.value, probabilities, plan, runner, progress, label)
        else:
            results = _run_with_progress(plan, runner, progress)
        seconds = time.perf_counter() - started
    from app.core.machine import machine_signature
    from app.resources import version
    from app.services import analysis

    stored_numerics = None if agent is None else plan.numerics
    machine = machine_signature().as_dict()
    report = analysis.run_report(
        learner, setting.value, probabilities, seed, results, seconds, stored_numerics, run_id, machine
    )
    report["atfq_state"] = None if agent is None else agent.atfq_state.value
    if human_model is not None:
        report["human_model"] = str(human_model)
        report["answer_check"] = answer_check.value
    if out is not None:
        analysis.write_trials_csv(out, results)
        analysis.write_run_metadata(out, report, version())
    if output_format is OutputFormat.json:
        if run_id is not None:  # the numbers `jpal analyse --runs ID` and the dashboard give for the stored run
            report["analysis"] = _stored_analysis(run_id)
        typer.echo(json.dumps(report, indent=2))
    else:
        typer.echo(analysis.format_table(report))
        if run_id is not None:
            typer.echo(f"stored as simulation run {run_id}")


def _human_rates(
    path: Path | None, answer_check: AnswerCheckChoice, q_learning: bool, lockstep: int | None
) -> DepartureRates | None:
    """The departure rates of the --human-model file (None: the perfect oracle)."""
    if path is None:
        if answer_check is not AnswerCheckChoice.accept:
            raise typer.BadParameter(
                "needs --human-model (the perfect oracle is never refused)", param_hint="'--answer-check'"
            )
        return None
    if q_learning:
        raise typer.BadParameter("is for the learning agents; Q-learning asks nothing", param_hint="'--human-model'")
    if lockstep is not None:
        # the lockstep numerics train K trials together against the perfect oracle only: refused,
        # not ignored (a silently ignored model would pass the oracle's trials off as the model's)
        raise typer.BadParameter(
            "cannot be combined with --lockstep (the lockstep numerics answer with the perfect oracle only; "
            "drop --lockstep to simulate the human model)",
            param_hint="'--human-model'",
        )
    from app.services.planning import load_model

    return load_model(path).departure_rates()


def _stored_analysis(run_id: int) -> dict[str, object]:
    from app.cli.database import migrated_session_factory
    from app.services.analysis import runs_tables

    return runs_tables(migrated_session_factory(), [run_id])


def _named_numerics(exact: bool, numerics: NumericsChoice | None, learner: str) -> str:
    """The numerics --exact / --numerics name (the default, lean-ftz, when neither is given)."""
    if numerics is None:
        return NumericsChoice.exact if exact else NumericsChoice.lean_ftz
    if learner == Q_LEARNING:
        raise typer.BadParameter("is for the learning agents; Q-learning has no network", param_hint="'--numerics'")
    if exact and numerics is not NumericsChoice.exact:
        raise typer.BadParameter(f"--exact names the exact numerics, not {numerics.value}", param_hint="'--numerics'")
    if numerics is NumericsChoice.compiled:
        from app.core.compiled_network import EXTRA_HINT, available

        if not available():
            raise typer.BadParameter(EXTRA_HINT, param_hint="'--numerics'")
    return numerics.value


def _check_lockstep(lockstep: int | None, learner: str, backend: BackendChoice, other_numerics: bool = False) -> None:
    if lockstep is None:
        return
    if learner == Q_LEARNING:
        raise typer.BadParameter("is for the learning agents; Q-learning has no network", param_hint="'--lockstep'")
    if other_numerics:
        raise typer.BadParameter(
            "cannot be combined with --exact or --numerics (it is a numerics of its own)", param_hint="'--lockstep'"
        )
    if backend is not BackendChoice.local:
        raise typer.BadParameter("is for --backend local", param_hint="'--lockstep'")


def _numerics(named: str, lockstep: int | None) -> tuple[str, int]:
    """The plan's numerics and lockstep for the named numerics / --lockstep K."""
    from app.core.lockstep import DEFAULT_LOCKSTEP
    from app.core.numerics import BATCHED

    if lockstep is not None:
        return BATCHED, lockstep
    return named, DEFAULT_LOCKSTEP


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
    from app.services.simulation import RayBackend, check_address, ray_connection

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

    from app.config import get_settings
    from app.services.simulation import RunRequest, run_and_store

    p_btfq, p_rec, p_atfq = probabilities
    atfq_state = AtfqState.RECORDED if plan.agent is None else plan.agent.atfq_state
    request = RunRequest(
        algorithm, setting, plan.trials, plan.seed, label, p_btfq, p_rec, p_atfq, plan.numerics, atfq_state.value
    )
    with tqdm(total=plan.trials, unit="trial", file=sys.stderr, disable=not progress) as bar:
        url = get_settings().sqlalchemy_url()
        return run_and_store(url, request, on_trial_done=lambda _: bar.update(), backend=runner)


def sweep(
    algorithm: Annotated[str, typer.Option(help="Comma-separated learners: parenting, jpal, jpal-ha.")],
    out: Annotated[Path, typer.Option(help="Directory for the CSV files (created if missing).", file_okay=False)],
    p_btfq: Annotated[str, typer.Option("--p-btfq", help="Comma-separated p_BTFQ values in [0, 1].")] = "0.95",
    p_rec: Annotated[str, typer.Option("--p-rec", help="Comma-separated p_REC values in [0, 1].")] = "0.8",
    p_atfq: Annotated[str, typer.Option("--p-atfq", help="Comma-separated p_ATFQ values in [0, 1].")] = "0.8",
    trials: Annotated[int, typer.Option(min=1, help="Trials per configuration.")] = 100,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="The seed of every configuration.")] = 0,
    workers: WorkersOption = None,
    backend: BackendOption = BackendChoice.local,
    address: AddressOption = None,
    batch_size: BatchSizeOption = None,
    progress: Annotated[bool, typer.Option(help="Progress bar on stderr.")] = True,
    atfq_state: AtfqStateOption = AtfqState.RECORDED,
    lockstep: LockstepOption = None,
    human_model: HumanModelOption = None,
    answer_check: AnswerCheckOption = AnswerCheckChoice.accept,
) -> None:
    """Run every combination of the listed algorithms and probabilities, each with the same seed
    (common random numbers); write one per-trial CSV per configuration and summary.csv to --out,
    and print the summary."""
    from tqdm import tqdm

    from app.services import analysis
    from app.services.simulation import run_sweep

    configs = _sweep_grid(algorithm, p_btfq, p_rec, p_atfq, atfq_state)
    _check_lockstep(lockstep, "", backend)
    human = _human_rates(human_model, answer_check, False, lockstep)
    retry = answer_check is AnswerCheckChoice.retry
    rows: list[dict[str, object]] = []
    with _trial_backend(backend, address, batch_size, workers) as runner:
        out.mkdir(parents=True, exist_ok=True)
        with tqdm(total=len(configs) * trials, unit="trial", file=sys.stderr, disable=not progress) as bar:
            numerics, slots = _numerics(NumericsChoice.lean_ftz, lockstep)
            runs = run_sweep(configs, trials, seed, runner, lambda _: bar.update(), numerics, slots, human, retry)
            for config, results, seconds in runs:
                analysis.write_trials_csv(out / config.file_name(), results)
                report = analysis.simulation_report(
                    config.algorithm, "grid", config.probabilities, seed, results, seconds
                )
                rows.append(analysis.sweep_row(config, report))
                # after each configuration: a stopped sweep keeps its rows
                analysis.write_rows_csv(out / "summary.csv", rows)
    typer.echo(analysis.format_sweep_table(rows))
    typer.echo(f"{len(rows)} configurations, seed {seed} for each; per-trial CSVs and summary.csv in {out}")


def _sweep_grid(
    algorithm: str, p_btfq: str, p_rec: str, p_atfq: str, atfq_state: AtfqState = AtfqState.RECORDED
) -> list[SweepConfig]:
    from app.services import simulation

    lists = (
        _parsed(simulation.parse_algorithms, algorithm, "--algorithm"),
        _parsed(simulation.parse_probabilities, p_btfq, "--p-btfq"),
        _parsed(simulation.parse_probabilities, p_rec, "--p-rec"),
        _parsed(simulation.parse_probabilities, p_atfq, "--p-atfq"),
    )
    try:
        return simulation.sweep_grid(*lists, atfq_state=atfq_state)
    except ValueError as error:
        raise typer.BadParameter(str(error)) from None


def _parsed(parse: Callable[[str], _T], text: str, flag: str) -> _T:
    """``parse(text)``, its ValueError a usage error of ``flag``."""
    try:
        return parse(text)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint=f"'{flag}'") from None
