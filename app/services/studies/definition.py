"""A study as a file: its definition, the New-study form's options as typed values.

``definition_of`` writes a stored study as a definition (what ``jpal study show`` prints);
``form_of`` reads one back into a ``StudyForm``, so the form and the file share one validator
(``validate_study``). The keys are the form's field names (except ``links``, which is not part of
a study); a key left out takes the form's default, an unknown key is refused (a misspelt option
must not fall silently to its default). A field added to the form is a key of the file as soon as
the study row has a column of that name (``COLUMN_OF`` names the exceptions).

``update_study`` rewrites a study from a definition. Once the study has sessions, it refuses to
change what its sessions run (``RUN_FIELDS``): the data already recorded would mean something
else. The rule extends the one for the protocol (app.services.participant.protocol.assign); the terms of entry
(codes, redirects, quota, inactivity limit, robot timeout) and the description stay free.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import studies as db_studies
from app.db.models import Study
from app.errors import Conflict, NotFound
from app.services.studies.catalogue import NewLink, create_study, study_row_columns
from app.services.studies.form import StudyDesign, StudyForm, StudyValidationError, validate_study

FORMAT = "jpal-study/1"
NOT_IN_FILE = ("links",)  # a form field that is not part of the study
FILE_KEYS = tuple(f.name for f in fields(StudyForm) if f.name not in NOT_IN_FILE)
COLUMN_OF = {"seeds": "seed_list"}  # a file key whose column has another name
RUN_FIELDS = (
    "algorithms",
    "setting",
    "p_btfq",
    "p_rec",
    "p_atfq",
    "map_art",
    "answer_check",
    "atfq_state",
    "language",
    "protocol",
    "seed_policy",
    "seeds",
    "robot_wait",
    "robot_shows_position",
)


class StudyFileError(ValueError):
    """A study file that cannot be read as a definition (one line, for the CLI)."""


class StudyNameNotFound(NotFound):
    """No study has this name."""


class StudyRunChange(Conflict):
    """The update would change what the study's existing sessions run."""


# ---- reading and writing the file ---------------------------------------------------------------


def parse_definition(text: str, toml: bool = False) -> dict[str, Any]:
    """The definition in ``text``: JSON, or TOML (``toml``); ``StudyFileError`` if it is neither."""
    try:
        data = tomllib.loads(text) if toml else json.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as error:
        raise StudyFileError(f"study file: not valid {'TOML' if toml else 'JSON'}: {error}") from None
    if not isinstance(data, dict):
        raise StudyFileError("study file: the definition is an object of the form's options")
    return data


def definition_text(definition: Mapping[str, Any]) -> str:
    """The definition as ``jpal study show`` prints it (JSON, keys in the form's order)."""
    return json.dumps(definition, indent=2, ensure_ascii=False) + "\n"


def definition_of(study: Study) -> dict[str, Any]:
    """The stored study as a definition: every option of the form, typed (lists, numbers, booleans,
    the protocol as an object; ``null`` for "not set")."""
    definition: dict[str, Any] = {"format": FORMAT}
    for key in FILE_KEYS:
        definition[key] = getattr(study, COLUMN_OF.get(key, key))
    definition["seeds"] = list(definition["seeds"] or [])
    definition["algorithms"] = list(definition["algorithms"])
    return definition


def form_of(definition: Mapping[str, Any]) -> StudyForm:
    """The form a definition fills; ``StudyFileError`` for an unknown key or a value of a type no
    option takes. The values themselves are checked by ``validate_study``, as the form's."""
    values = dict(definition)
    given_format = values.pop("format", FORMAT)
    if given_format != FORMAT:
        raise StudyFileError(f"study file: format {str(given_format)[:40]!r} is not {FORMAT!r}")
    unknown = [key for key in values if key not in FILE_KEYS]
    if unknown:
        raise StudyFileError(f"study file: unknown key {unknown[0]!r}; the keys are {', '.join(FILE_KEYS)}")
    form = StudyForm()
    for key, value in values.items():
        setattr(form, key, _form_value(key, value, getattr(form, key)))
    return form


def _form_value(key: str, value: Any, default: Any) -> Any:
    """A typed file value as the form's raw string (or list of strings)."""
    if isinstance(default, list):
        if not isinstance(value, list) or not all(isinstance(item, str) for item in value):
            raise StudyFileError(f"study file: {key} is a list of names")
        return value
    if value is None:
        return ""
    if isinstance(value, bool):
        return "on" if value else ""
    if isinstance(value, int | float | str):
        return str(value)
    if isinstance(value, list) and all(isinstance(item, int) and not isinstance(item, bool) for item in value):
        return " ".join(str(item) for item in value)
    if isinstance(value, dict):
        return json.dumps(value)
    raise StudyFileError(f"study file: {key} has a value of the wrong type")


# ---- studies from definitions -------------------------------------------------------------------


def create_from_definition(
    factory: sessionmaker[Session], definition: Mapping[str, Any], link_count: int, base_url: str
) -> tuple[int, list[NewLink]]:
    """A new study from the definition and its first ``link_count`` links (one validation: the form's)."""
    design, _ = validate_study(form_of(definition))
    return create_study(factory, design, link_count, base_url)


def study_definition(factory: sessionmaker[Session], name: str) -> dict[str, Any]:
    """The definition of the study named ``name``, or ``StudyNameNotFound``."""
    with factory() as db:
        return definition_of(_study_named(db, name))


def update_study(factory: sessionmaker[Session], name: str, changes: Mapping[str, Any]) -> list[str]:
    """Rewrite the study with the definition's keys changed (the others keep their values); returns
    the changed keys. A study with sessions keeps what they run (``StudyRunChange``)."""
    if changes.get("name", name) != name:
        raise StudyFileError("study file: update keeps the study's name; leave out name or give the same")
    with factory() as db, db.begin():
        study = _study_named(db, name)
        db_studies.lock_study(db, study)
        current = definition_of(study)
        design, _ = validate_study(form_of({**current, **changes}))
        changed = [key for key, value in definition_of(_with_design(study, design)).items() if current[key] != value]
        frozen = [key for key in changed if key in RUN_FIELDS]
        if frozen and db_studies.algorithm_counts(db, study.id):
            raise StudyRunChange(
                f"the study {name!r} already has sessions: {', '.join(frozen)} cannot change "
                "(make a new study for another design)"
            )
        return changed


def _with_design(study: Study, design: StudyDesign) -> Study:
    for column, value in study_row_columns(design).items():
        if column != "name":
            setattr(study, column, value)
    return study


def _study_named(db: Session, name: str) -> Study:
    study = db_studies.study_by_name(db, name)
    if study is None:
        raise StudyNameNotFound(f"no study is named {name!r}")
    return study


__all__ = [
    "FILE_KEYS",
    "StudyFileError",
    "StudyNameNotFound",
    "StudyRunChange",
    "StudyValidationError",
    "create_from_definition",
    "definition_of",
    "definition_text",
    "form_of",
    "parse_definition",
    "study_definition",
    "update_study",
]
