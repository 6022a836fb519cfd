"""Commands about participant sessions: ``jpal link`` makes one, ``jpal bot`` plays one through
the HTTP API, ``jpal replay`` prints one's timeline, ``jpal export`` writes them all as CSV (or
Parquet)."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from app.cli.database import migrated_manager, migrated_session_factory
from app.core.algorithms import Algorithm, Setting
from app.db import ANSWER_CHECK_MODES, MAX_ROW_ID, MAX_SEED, MAX_STUDY_NAME

# The choices of --answer-check, made from the one list of them (the type ignore: mypy cannot list
# the members of an enum made from a variable).
AnswerCheck = StrEnum("AnswerCheck", {mode: mode for mode in ANSWER_CHECK_MODES})  # type: ignore[misc]


class TableFormat(StrEnum):
    csv = "csv"
    parquet = "parquet"


def _link(base_url: str, token: str) -> str:
    return f"{base_url.rstrip('/')}/s/{token}"


def link(
    algorithm: Annotated[Algorithm, typer.Option(case_sensitive=False)] = Algorithm.JPAL_HA,
    setting: Annotated[Setting, typer.Option(case_sensitive=False)] = Setting.CONSERVATIVE,
    study: Annotated[str, typer.Option(help="Study name (created if new).")] = "default",
    answer_check: Annotated[
        AnswerCheck | None, typer.Option(case_sensitive=False, help=" or ".join(ANSWER_CHECK_MODES) + ".")
    ] = None,
    seed: Annotated[int | None, typer.Option(min=0, max=MAX_SEED, help="Session seed (random if not given).")] = None,
    robot: Annotated[bool, typer.Option(help="Also print a robot key for the session (docs/robot.md).")] = False,
    language: Annotated[
        str | None,
        typer.Option(help="Participants' language of a new study (en, or a catalogue of locales/); default en."),
    ] = None,
    entry: Annotated[
        bool, typer.Option("--entry", help="Print the study's entry link (one URL for every participant) instead.")
    ] = False,
    protocol: Annotated[
        Path | None,
        typer.Option(help="A JSON file: the study's pages and questionnaire (docs/study-protocol.md).", dir_okay=False),
    ] = None,
) -> None:
    """Create a participant session and print its link (one line; with --robot a second line: its robot key)."""
    if not study.strip() or len(study) > MAX_STUDY_NAME:
        raise typer.BadParameter(f"a study name has 1 to {MAX_STUDY_NAME} characters", param_hint="--study")
    from app.languages import shipped_languages  # Babel: only for a command that runs

    if language is not None and language not in shipped_languages():
        raise typer.BadParameter(f"the language is one of {', '.join(shipped_languages())}", param_hint="--language")
    if entry and (robot or seed is not None):
        raise typer.BadParameter("--entry makes no session: leave out --robot and --seed", param_hint="--entry")
    from app.config import get_settings
    from app.services.participant import InvalidLanguage

    spec = _protocol_file(protocol) if protocol is not None else None
    settings = get_settings()
    manager = migrated_manager(settings)
    if protocol is not None:
        from app.services.participant.protocol import give_protocol

        give_protocol(manager.session_factory, study, spec, language)
    if entry:
        from app.services.studies import entry_link_of

        typer.echo(entry_link_of(manager.session_factory, study, settings.base_url))
        return
    try:
        token, session_id = manager.create_session(
            study_name=study,
            algorithm=algorithm.value,
            setting=setting.value,
            answer_check=answer_check.value if answer_check else None,
            seed=seed,
            language=language,
        )
    except InvalidLanguage as error:  # the existing study has another language
        raise typer.BadParameter(str(error), param_hint="--language") from error
    typer.echo(_link(settings.base_url, token))
    if robot:
        from app.services.robot import new_robot_key

        typer.echo(f"robot key: {new_robot_key(manager.session_factory, session_id)}")


def _protocol_file(path: Path) -> dict[str, object] | None:
    """The protocol of a JSON file, checked (a ValueError, the CLI's one error line, if not)."""
    from app.services.studies import parse_protocol_field

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise typer.BadParameter(f"cannot read {path}: {error}", param_hint="--protocol") from None
    try:
        return parse_protocol_field(text)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="--protocol") from None


def bot(
    url: Annotated[str, typer.Argument(help="A participant link: http(s)://HOST/s/TOKEN")],
    think: Annotated[int, typer.Option(min=0, max=600_000, help="Think time per answer, ms (±50%).")] = 0,
    mistakes: Annotated[float, typer.Option(min=0.0, max=1.0, help="Rate of wrong answers.")] = 0.0,
    seed: Annotated[int | None, typer.Option(min=0, help="Seed of the bot's own choices.")] = None,
    human_model: Annotated[
        Path | None,
        typer.Option(
            "--human-model",
            dir_okay=False,
            help="Answer as this human model (jpal fit-human) would: its departures and response times; "
            "not with --mistakes. See docs/planning.md.",
        ),
    ] = None,
) -> None:
    """Play a session through the HTTP API as the simulated human; print its counters."""
    from app.services.simulation import BotError
    from app.services.simulation import play_session as play

    model = None
    if human_model is not None:
        if mistakes:
            raise typer.BadParameter("give either --mistakes or --human-model", param_hint="'--human-model'")
        from app.services.planning import load_model

        model = load_model(human_model)
    try:
        result = play(url, think_ms=think, mistakes=mistakes, seed=seed, human_model=model)
    except (BotError, OSError) as error:
        raise ValueError(str(error)) from error
    except Exception as error:  # httpx transport errors
        raise ValueError(f"cannot reach {url}: {error}") from error
    typer.echo(json.dumps(result.summary(), indent=2))


def export_csv(
    out: Annotated[
        Path | None, typer.Option(help="Directory for the CSV files (created if missing).", file_okay=False)
    ] = None,
    study: Annotated[int | None, typer.Option(min=1, max=MAX_ROW_ID, help="Study id (default: all studies).")] = None,
    bundle: Annotated[
        Path | None,
        typer.Option(
            help="Write one zip instead: every table, codebook, study.json, datapackage.json.", dir_okay=False
        ),
    ] = None,
    preferences: Annotated[
        Path | None, typer.Option(help="Write the accepted preference answers as JSONL (docs/data.md).", dir_okay=False)
    ] = None,
    table_format: Annotated[
        TableFormat,
        typer.Option(
            "--format", case_sensitive=False, help="Files of --out: csv, or parquet (needs the parquet extra)."
        ),
    ] = TableFormat.csv,
    fast_ms: Annotated[
        int | None, typer.Option("--fast-ms", min=0, max=60_000, help="quality.csv: very fast answers are under this.")
    ] = None,
    pause_ms: Annotated[
        int | None,
        typer.Option("--pause-ms", min=1_000, max=3_600_000, help="quality.csv: active time leaves out longer pauses."),
    ] = None,
    min_agreement: Annotated[
        float | None, typer.Option("--min-agreement", min=0.0, max=1.0, help="quality.csv: flag agreement below this.")
    ] = None,
    max_fast_share: Annotated[
        float | None,
        typer.Option(
            "--max-fast-share", min=0.0, max=1.0, help="quality.csv: flag a larger share of very fast answers."
        ),
    ] = None,
) -> None:
    """Write the CSV (or Parquet) tables (docs/codebook.md), a bundle zip and/or preferences JSONL;
    print row counts. quality.csv flags with each study's thresholds (set on its analysis page);
    --fast-ms, --pause-ms, --min-agreement and --max-fast-share replace them for this export."""
    from app.services.data import run_export

    if out is None and bundle is None and preferences is None:
        raise typer.BadParameter("give --out DIR, --bundle FILE.zip or --preferences FILE.jsonl", param_hint="--out")
    parquet = table_format is TableFormat.parquet
    if parquet and out is None:
        raise typer.BadParameter("parquet is for the tables of --out DIR", param_hint="--format")
    given = {"fast_ms": fast_ms, "pause_ms": pause_ms, "min_agreement": min_agreement, "max_fast_share": max_fast_share}
    overrides = {name: value for name, value in given.items() if value is not None}
    factory = migrated_session_factory()
    for path, rows in run_export(factory, study, out, bundle, preferences, parquet, overrides):
        typer.echo(f"{path}: {rows} rows")


def replay_session(
    session_id: Annotated[int, typer.Argument(min=1, max=MAX_ROW_ID, help="Participant session id.")],
    policy: Annotated[bool, typer.Option("--policy", help="Draw the final policy on the map.")] = False,
) -> None:
    """Print a session's timeline from its stored log: one line per event (seq, time, what happened)."""
    import torch

    from app.core.gridworld import GridMap
    from app.errors import AppError
    from app.services import data

    torch.set_num_threads(1)  # as `jpal serve`: the replayed agent is the live one, and fast on a busy machine
    factory = migrated_session_factory()
    try:
        story = data.timeline(factory, session_id)
        for line in data.timeline_lines(story["frames"]):
            typer.echo(line)
        if policy:
            final = data.PolicyReplayer(factory).policy(session_id)
            typer.echo(f"policy after {final['answers']} answers (most likely move in each free cell):")
            if final["recomputed"]:
                typer.echo(
                    f"(a re-computation on this machine that left the record at answer {final['left_record_at']}:"
                    " not the policy the participant's agent had)"
                )
            typer.echo(data.policy_ascii(GridMap.from_ascii(story["grid"]["art"]), final["cells"]))
    except AppError as error:
        raise ValueError(str(error)) from error
