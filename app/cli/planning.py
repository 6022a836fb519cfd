"""``jpal fit-human`` and ``jpal plan``: a human model from a study's sessions (or written as
"mistakes m"), and the power of a planned study by simulation (docs/planning.md)."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from app.cli.simulations import (
    AddressOption,
    AnswerCheckChoice,
    AnswerCheckOption,
    BackendChoice,
    BackendOption,
    BatchSizeOption,
    WorkersOption,
    _parsed,
    _trial_backend,
)
from app.core.algorithms import Setting
from app.db import MAX_SEED

if TYPE_CHECKING:
    from app.services.planning import HumanModel, PlanResult


def fit_human(
    out: Annotated[Path, typer.Option(help="Write the model's JSON here.", dir_okay=False)],
    study: Annotated[str | None, typer.Option(help="Fit from this study's finished, not excluded sessions.")] = None,
    sessions: Annotated[
        str | None, typer.Option(help="Comma-separated session ids of the study to fit from instead (a pilot).")
    ] = None,
    mistakes: Annotated[
        float | None,
        typer.Option(min=0.0, max=1.0, help="Write the hand model 'mistakes M on every kind' instead of fitting."),
    ] = None,
) -> None:
    """Fit a human model (departure rates per query kind, response times) from a study, or write
    the hand model of --mistakes; print it."""
    from app.services.planning import mistakes_model, save_model

    if (study is None) == (mistakes is None):
        raise typer.BadParameter("give --study NAME to fit, or --mistakes M for the hand model", param_hint="'--study'")
    if mistakes is not None:
        if sessions is not None:
            raise typer.BadParameter("is for --study", param_hint="'--sessions'")
        model = mistakes_model(mistakes)
    else:
        assert study is not None
        model = _fitted(study, None if sessions is None else _parsed(_session_ids, sessions, "--sessions"))
    save_model(model, out)
    typer.echo(format_model(model))
    typer.echo(f"written to {out}")


def _session_ids(text: str) -> list[int]:
    ids = []
    for item in text.split(","):
        if not item.strip().isdigit():
            raise ValueError(f"{item.strip()!r} is not a session id")
        ids.append(int(item))
    return ids


def _fitted(study: str, session_ids: list[int] | None) -> HumanModel:
    from app.cli.database import migrated_session_factory
    from app.resources import version
    from app.services.planning import fit_study

    return fit_study(migrated_session_factory(), study, session_ids, app_version=version())


def format_model(model: HumanModel) -> str:
    """The model as a table: one line per (kind, departure) and per kind's response times."""
    lines = [f"human model from {model.source.get('study') or model.source.get('method')}"]
    for kind, body in model.kinds.items():
        lines.append(f"{kind} ({body.answers if body.answers is not None else '-'} first answers)")
        for name, estimate in body.departures.items():
            counts = "" if estimate.opportunities is None else f"  {estimate.events}/{estimate.opportunities}"
            lines.append(f"  {name:<20} {estimate.rate:.3f}  [{estimate.low:.3f}, {estimate.high:.3f}]{counts}")
        times = body.response_ms
        if times is not None:
            check = "" if times.ks_p is None else f"  KS D={times.ks_statistic:.3f} p={times.ks_p:.3f}"
            lines.append(
                f"  response ms          lognormal median {times.median_ms:.0f} mean {times.mean_ms:.0f}{check}"
            )
    return "\n".join(lines)


def plan(
    algorithm: Annotated[str, typer.Option(help="Comma-separated arms: parenting, jpal, jpal-ha.")],
    counter: Annotated[
        str, typer.Option(help="Comma-separated counters: deaths, btfqs, human_questions, steps, episodes, minutes.")
    ] = "deaths",
    sizes: Annotated[
        str, typer.Option(help="Comma-separated candidate sizes per arm (each at least 2).")
    ] = "8,16,32,64,128",
    setting: Annotated[
        Setting, typer.Option(case_sensitive=False, help="Query probabilities preset.")
    ] = Setting.CONSERVATIVE,
    human_model: Annotated[
        Path | None, typer.Option("--human-model", dir_okay=False, help="The human (default: the perfect oracle).")
    ] = None,
    answer_check: AnswerCheckOption = AnswerCheckChoice.accept,
    pool_trials: Annotated[int, typer.Option(min=2, help="Simulated trials per algorithm (the pool).")] = 200,
    pool: Annotated[
        list[str] | None,
        typer.Option(help="ALGORITHM=CSV: take that arm's pool from a jpal simulate --out file (repeatable)."),
    ] = None,
    studies: Annotated[int, typer.Option(help="Virtual studies per size.")] = 1000,
    alpha: Annotated[float, typer.Option(help="Significance level of the test.")] = 0.05,
    target: Annotated[float, typer.Option(help="Target power.")] = 0.8,
    rate: Annotated[float | None, typer.Option(min=0.0, help="Payment per participant hour, for the cost.")] = None,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="Seed of the pools and of the resampling.")] = 0,
    workers: WorkersOption = None,
    backend: BackendOption = BackendChoice.local,
    address: AddressOption = None,
    batch_size: BatchSizeOption = None,
    out: Annotated[
        Path | None, typer.Option(help="Write the table here (CSV) and its plot beside it (.png).", dir_okay=False)
    ] = None,
    progress: Annotated[bool, typer.Option(help="Progress on stderr.")] = True,
) -> None:
    """How many participants per arm a study needs: power by simulation of the analysis page's
    test (Kruskal-Wallis, Dunn/Holm) per candidate size, from pools of simulated trials."""
    from app.services.planning import PlanRequest, load_model, run_plan
    from app.services.simulation import parse_algorithms

    algorithms = _parsed(parse_algorithms, algorithm, "--algorithm")
    model = None if human_model is None else load_model(human_model)
    if model is None and answer_check is not AnswerCheckChoice.accept:
        raise typer.BadParameter(
            "needs --human-model (the perfect oracle is never refused)", param_hint="'--answer-check'"
        )
    request = PlanRequest(
        algorithms=algorithms,
        counters=tuple(_parsed(_names, counter, "--counter")),
        sizes=tuple(_parsed(_sizes, sizes, "--sizes")),
        setting=setting,
        model=model,
        retry=answer_check is AnswerCheckChoice.retry,
        pool_trials=pool_trials,
        pool_files=_parsed(_pool_files, ",".join(pool or []), "--pool") if pool else {},
        seed=seed,
        alpha=alpha,
        studies=studies,
        target=target,
    )
    request.check()
    started = time.perf_counter()
    simulated = [a for a in algorithms if a not in request.pool_files]
    if simulated:
        with _trial_backend(backend, address, batch_size, workers) as runner:
            result = run_plan(request, runner, _progress_line if progress else None)
    else:
        result = run_plan(request, None, _progress_line if progress else None)
    if progress:
        typer.echo("", err=True)
    typer.echo(format_plan(result, rate))
    typer.echo(
        f"wall time {time.perf_counter() - started:.1f} s (pools {result.pool_seconds:.1f} s, "
        f"virtual studies {result.power_seconds:.1f} s)"
    )
    if out is not None:
        _write(result, out, rate)


def _names(text: str) -> list[str]:
    names = [item.strip() for item in text.split(",")]
    if any(not name for name in names):
        raise ValueError(f"empty item in {text!r}")
    return names


def _sizes(text: str) -> list[int]:
    values = []
    for item in _names(text):
        try:
            values.append(int(item))
        except ValueError:
            raise ValueError(f"{item!r} is not a whole number") from None
    if len(set(values)) != len(values):
        raise ValueError(f"a size is repeated in {text!r}")
    return sorted(values)


def _pool_files(text: str) -> dict[str, Path]:
    files = {}
    for item in _names(text):
        name, sep, path = item.partition("=")
        if not sep or not path:
            raise ValueError(f"{item!r} is not ALGORITHM=CSV")
        files[name.strip().lower()] = Path(path)
    return files


def _progress_line(stage: str, done: int, total: int) -> None:
    sys.stderr.write(f"\r{stage}: {done}/{total}   ")
    sys.stderr.flush()


def format_plan(result: PlanResult, rate: float | None) -> str:
    """The plan's table and what bounds it."""
    request, power = result.request, result.power
    human = (
        "perfect oracle"
        if request.model is None
        else f"human model ({request.model.source.get('study') or request.model.source.get('method')})"
    )
    lines = [
        f"plan: {', '.join(request.algorithms)}, {request.setting.value}, {human}, answer check "
        f"{'retry' if request.retry else 'accept'}; alpha {request.alpha}, {request.studies} virtual studies per size",
        "pools: " + ", ".join(f"{arm} {size} trials" for arm, size in power.pool_sizes.items()),
        f"{'counter':<16} {'comparison':<22} {'n/arm':>6} {'power':>6}  95% interval     found",
    ]
    for point in power.points:
        low, high = point.interval
        lines.append(
            f"{point.counter:<16} {point.comparison:<22} {point.size:>6} {point.power:>6.3f}  [{low:.3f}, {high:.3f}]  "
            f"{point.found}/{point.studies}"
        )
    for counter, first, second in power.comparisons():
        smallest = power.smallest_size(counter, first, second)
        reached = (
            f"{smallest} per arm" if smallest is not None else f"none of the sizes (> {max(request.sizes)} per arm)"
        )
        pool_p = power.pool_p.get((counter, first, second))
        pool_text = "not applicable" if pool_p is None else f"{pool_p:.3g}"
        lines.append(
            f"{counter}, {first} vs {second}: power {power.target:.0%} reached at {reached}; "
            f"the pools' own p = {pool_text}"
        )
    smallest_pool = min(power.pool_sizes.values())
    if max(request.sizes) > smallest_pool:
        lines.append(
            f"note: sizes above {smallest_pool} per arm exceed the smallest pool; their power assumes "
            "the pools' effect is the true one"
        )
    for arm, minutes in result.minutes_per_participant().items():
        if minutes is not None:
            cost = "" if rate is None else f" (cost {minutes / 60 * rate:.2f} per participant at {rate} per hour)"
            lines.append(f"expected minutes per participant, {arm}: {minutes:.1f}{cost}")
    return "\n".join(lines)


def _write(result: PlanResult, out: Path, rate: float | None) -> None:
    from app.services import analysis

    analysis.write_rows_csv(out, result.rows(rate))
    image = out.with_suffix(".png")
    image.write_bytes(analysis.power_plot_png(result.plot_series(), result.power.target))
    typer.echo(f"table in {out}, plot in {image}")
