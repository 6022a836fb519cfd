"""``jpal seeds``: representative seeds for a study's fixed seed or seed list (app.services.studies.seeds)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from app.core.algorithms import Algorithm, AtfqState, Setting
from app.db import MAX_SEED

CANDIDATES = (2, 10_000)


def seeds(
    algorithm: Annotated[Algorithm, typer.Option(case_sensitive=False)] = Algorithm.JPAL_HA,
    setting: Annotated[Setting, typer.Option(case_sensitive=False)] = Setting.CONSERVATIVE,
    candidates: Annotated[
        int, typer.Option(min=CANDIDATES[0], max=CANDIDATES[1], help="Seeds to simulate (--first, --first + 1, ...).")
    ] = 50,
    top: Annotated[int, typer.Option(min=1, max=CANDIDATES[1], help="How many of the closest to list.")] = 5,
    first: Annotated[int, typer.Option(min=0, max=MAX_SEED - CANDIDATES[1], help="The first candidate seed.")] = 0,
    atfq_state: Annotated[AtfqState, typer.Option("--atfq-state", case_sensitive=False)] = AtfqState.RECORDED,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of a table.")] = False,
) -> None:
    """Simulate candidate seeds as the simulated human and list those whose counters (deaths, BTFQs,
    recordings, ATFQs, steps, each standardised by its s.d.) are closest to the candidates' means."""
    import torch

    from app.core.algorithms import AgentConfig
    from app.services.studies import representative_seeds

    if top > candidates:
        raise typer.BadParameter("--top is at most --candidates", param_hint="--top")
    torch.set_num_threads(1)
    config = AgentConfig.for_algorithm(algorithm.value, setting.value, atfq_state=atfq_state.value)
    found = representative_seeds(config, candidates, top, first)
    if as_json:
        rows = [{"seed": r.seed, "distance": r.distance, "counters": r.counters} for r in found.ranked]
        report = {"candidates": found.candidates, "optimal": found.optimal, "means": found.means, "seeds": rows}
        typer.echo(json.dumps(report, indent=2))
        return
    means = ", ".join(f"{name} {value:.1f} ± {found.sds[name]:.1f}" for name, value in found.means.items())
    typer.echo(f"{found.optimal} of {found.candidates} candidate seeds found the optimal policy; means: {means}")
    typer.echo("seed  distance  " + "  ".join(found.means))
    for ranked in found.ranked:
        counters = "  ".join(str(ranked.counters[name]) for name in found.means)
        typer.echo(f"{ranked.seed}  {ranked.distance:.3f}  {counters}")
