"""``jpal study``: a study as a file. ``create`` makes one from a definition (JSON, or TOML by
its .toml name), ``show`` prints a study's definition, ``update`` changes a study's options from
one (docs/running-a-study.md, "A study as a file")."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from app.cli.database import migrated_session_factory
from app.db import MAX_STUDY_NAME

study_app = typer.Typer(
    help="A study as a file: create, show and update a study from its definition (JSON or TOML).",
    no_args_is_help=True,
)

FileArgument = Annotated[
    str, typer.Argument(help="The definition: a JSON file, a .toml file, or - for JSON (or TOML) on stdin.")
]


def _definition(source: str) -> dict[str, Any]:
    """The definition read from ``source`` (a path or ``-``); a one-line error if unreadable."""
    from app.services.studies import parse_definition

    if source == "-":
        text = sys.stdin.read()
        return parse_definition(text, toml=not text.lstrip().startswith(("{", "[")))
    path = Path(source)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise typer.BadParameter(f"cannot read {path}: {error}", param_hint="FILE") from None
    return parse_definition(text, toml=path.suffix.lower() == ".toml")


def _one_line(error: Exception) -> ValueError:
    """The service's refusal as the CLI's one error line."""
    return ValueError(" ".join(str(error).split()))


@study_app.command("create")
def create(
    source: FileArgument,
    name: Annotated[
        str | None,
        typer.Option(help=f"The new study's name (instead of the file's; 1 to {MAX_STUDY_NAME} characters)."),
    ] = None,
    links: Annotated[int, typer.Option(min=0, max=1000, help="Participant links to create with it.")] = 0,
) -> None:
    """Create a study from a definition; print its id, its entry link and any --links."""
    from app.config import get_settings
    from app.errors import AppError
    from app.services.studies import create_from_definition, entry_link_of

    definition = _definition(source)
    if name is not None:
        definition["name"] = name
    settings = get_settings()
    factory = migrated_session_factory(settings)
    try:
        study_id, new_links = create_from_definition(factory, definition, links, settings.base_url)
    except AppError as error:
        raise _one_line(error) from error
    typer.echo(f"study {study_id}: {definition.get('name', '')}")
    typer.echo(f"entry link: {entry_link_of(factory, str(definition['name']).strip(), settings.base_url)}")
    for link in new_links:
        typer.echo(link.url)


@study_app.command("show")
def show(name: Annotated[str, typer.Argument(help="The study's name.")]) -> None:
    """Print the study's definition (JSON; `jpal study create` reads it back)."""
    from app.errors import AppError
    from app.services.studies import definition_text, study_definition

    try:
        typer.echo(definition_text(study_definition(migrated_session_factory(), name)), nl=False)
    except AppError as error:
        raise _one_line(error) from error


@study_app.command("update")
def update(name: Annotated[str, typer.Argument(help="The study's name.")], source: FileArgument) -> None:
    """Change the options the definition gives (the others keep theirs). A study with sessions
    keeps what they run: algorithms, setting, probabilities, map, answer check, language, protocol,
    seeds, robot pacing."""
    from app.errors import AppError
    from app.services.studies import update_study

    try:
        changed = update_study(migrated_session_factory(), name, _definition(source))
    except AppError as error:
        raise _one_line(error) from error
    typer.echo(f"updated {name}: {', '.join(changed)}" if changed else f"{name}: nothing to change")
