"""Studies and their participant links, as the experimenter designs them on the dashboard.

A study fixes what its sessions run: one or several algorithms (new sessions rotate through them
in the listed order, so that their counts never differ by more than one), the query
probabilities (a setting, optionally overridden value by value), the map, the answer-check mode
and an optional completion redirect. Each link is a new session with its own random seed. Only a
hash of a link's token is stored, so a link can be shown only in the response that creates it.
The form a design comes from, and its validation, are in app.services.studies.form.

Recruitment platforms append parameters such as ``PROLIFIC_PID`` to a link; the allow-listed ones
are stored with the session the first time its page is opened with them.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import quote

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.core.algorithms import Algorithm
from app.db import entry as db_entry
from app.db import sessions as stored_sessions
from app.db import studies as db_studies
from app.db.models import Study
from app.errors import StudyNotFound
from app.services.participant import hash_token, new_session
from app.services.participant.events import LogEvent
from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL
from app.services.studies import completion
from app.services.studies.form import StudyDesign, StudyValidationError, parse_link_count
from app.services.studies.sessions import session_plan

URL_PARAM_NAMES = (
    "PROLIFIC_PID",
    "STUDY_ID",
    "SESSION_ID",
    "workerId",
    "assignmentId",
    "hitId",
    "participant_id",
    "PID",
)
MAX_URL_PARAM_LENGTH = 200


@dataclass(frozen=True)
class NewLink:
    """A participant link, shown once: the token is not stored."""

    session_id: int
    algorithm: str
    url: str


# ---- studies and links ------------------------------------------------------------------------


def create_study(
    factory: sessionmaker[Session], design: StudyDesign, link_count: int, base_url: str, owner_id: int | None = None
) -> tuple[int, list[NewLink]]:
    """Create the study (owned by account ``owner_id``) and its first ``link_count`` links in one
    transaction."""
    taken = StudyValidationError({"name": f"a study named {design.name!r} already exists"})
    try:
        with factory() as db, db.begin():
            if db_studies.study_by_name(db, design.name) is not None:
                raise taken
            row = study_row(design)
            row.owner_id = owner_id
            study = db_studies.add_study(db, row)
            return study.id, _add_links(db, study, link_count, base_url)
    except IntegrityError as error:  # the same name created concurrently
        raise taken from error


def create_links(factory: sessionmaker[Session], study_id: int, count: int, base_url: str) -> list[NewLink]:
    """``count`` (1..1000) new links of the study, in one transaction."""
    parse_link_count(count)
    with factory() as db, db.begin():
        study = stored_sessions.study_by_id(db, study_id, lock=True)
        if study is None:
            raise StudyNotFound(f"no study has id {study_id}")
        return _add_links(db, study, count, base_url)


DEMO_STUDY = "demo"


def demo_links(factory: sessionmaker[Session], base_url: str) -> list[NewLink]:
    """New links of the demo study, one per algorithm (the study is created on first use)."""
    algorithms = [algorithm.value for algorithm in Algorithm]
    description = "A demo study: one session per algorithm, Island Navigation, conservative setting."
    with factory() as db, db.begin():
        study = stored_sessions.get_or_create_study(db, DEMO_STUDY, description=description)
        db_studies.lock_study(db, study)
        study.algorithms = algorithms
        if not db_studies.algorithm_counts(db, study.id):  # a new demo shows every page; an old one keeps its own
            study.protocol = EXAMPLE_PROTOCOL
        return _add_links(db, study, len(algorithms), base_url)


def study_row(design: StudyDesign) -> Study:
    """A new, unsaved study row of the design."""
    return Study(**study_row_columns(design))


def study_row_columns(design: StudyDesign) -> dict[str, Any]:
    """The ``Study`` columns a design fills (a new study's, or an updated one's)."""
    return {
        "name": design.name,
        "description": design.description,
        "algorithms": list(design.algorithms),
        "setting": design.setting,
        "p_btfq": design.p_btfq,
        "p_rec": design.p_rec,
        "p_atfq": design.p_atfq,
        "map_art": None if design.grid is None else "\n".join(design.grid.art),
        "answer_check": design.answer_check,
        "completion_redirect_url": design.completion_redirect_url,
        "robot_wait": design.robot_wait,
        "robot_timeout_s": design.robot_timeout_s,
        "robot_shows_position": design.robot_shows_position,
        "atfq_state": design.atfq_state,
        "language": design.language,
        **design.entry.columns(),
        "protocol": design.protocol,
    }


def balanced_assignment(algorithms: Sequence[str], counts: Mapping[str, int], count: int) -> list[str]:
    """The algorithms of ``count`` new sessions: each goes to the least-used algorithm so far,
    ties broken by the study's order (a plain rotation when the study starts empty)."""
    totals = {algorithm: counts.get(algorithm, 0) for algorithm in algorithms}
    chosen = []
    for _ in range(count):
        algorithm = min(algorithms, key=lambda a: totals[a])  # min() keeps the first of equals
        totals[algorithm] += 1
        chosen.append(algorithm)
    return chosen


def _add_links(db: Session, study: Study, count: int, base_url: str) -> list[NewLink]:
    counts = db_entry.counted_algorithm_counts(db, study.id, study.count_inactive)
    algorithms = balanced_assignment(study.algorithms, counts, count)
    openings: dict[str, LogEvent] = {}  # one fresh agent per algorithm (see new_session)
    made = {a: db_entry.sessions_of_algorithm(db, study.id, a) for a in set(algorithms)}
    links = []
    for algorithm in algorithms:
        plan = session_plan(db, study, algorithm, made[algorithm])
        made[algorithm] += 1
        created = new_session(db, study, plan, openings.get(algorithm))
        openings.setdefault(algorithm, created.opening)
        links.append(NewLink(created.row.id, created.row.algorithm, f"{base_url.rstrip('/')}/s/{created.token}"))
    return links


def links_csv(links: Sequence[NewLink]) -> str:
    """The links as CSV: session_id, algorithm, url."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\r\n")
    writer.writerow(["session_id", "algorithm", "url"])
    writer.writerows([link.session_id, link.algorithm, link.url] for link in links)
    return buffer.getvalue()


def links_csv_data_uri(links: Sequence[NewLink]) -> str:
    """A ``data:`` URI of ``links_csv`` for a download link."""
    return "data:text/csv;charset=utf-8," + quote(links_csv(links), safe="")


# ---- reading ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudySummary:
    """A study with the number of its sessions in each status."""

    study: Study
    counts: dict[str, int]

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def list_studies(factory: sessionmaker[Session]) -> list[StudySummary]:
    """Every study, newest first, with its session counts."""
    with factory() as db:
        counts = db_studies.status_counts(db)
        studies = list(db_studies.all_studies(db))
        db.expunge_all()
    return [StudySummary(study, counts.get(study.id, {})) for study in studies]


def get_study(factory: sessionmaker[Session], study_id: int) -> Study:
    """The study (detached), or ``StudyNotFound``."""
    with factory() as db:
        study = stored_sessions.study_by_id(db, study_id)
        if study is None:
            raise StudyNotFound(f"no study has id {study_id}")
        db.expunge(study)
    return study


# ---- participant side -------------------------------------------------------------------------


def recruitment_params(query: Mapping[str, str]) -> dict[str, str]:
    """The allow-listed recruitment parameters of a link's query string; other names, and values
    longer than 200 characters or with control characters, are left out."""
    return {
        name: value
        for name, value in query.items()
        if name in URL_PARAM_NAMES and len(value) <= MAX_URL_PARAM_LENGTH and value.isprintable()
    }


def record_url_params(factory: sessionmaker[Session], token: str, query: Mapping[str, str]) -> bool:
    """Store the link's recruitment parameters with its session unless some are stored already
    (the first open that carries them wins). Returns whether they were stored."""
    params = recruitment_params(query)
    if not params:
        return False
    with factory() as db, db.begin():
        participant_session = stored_sessions.session_by_token_hash(db, hash_token(token), lock=True)
        if participant_session is None or participant_session.url_params:
            return False
        participant_session.url_params = params
        return True


def completion_url(factory: sessionmaker[Session], token: str, state: Mapping[str, Any]) -> str | None:
    """The study's completion redirect (a template, app.services.studies.completion) once finished."""
    if state.get("status") != "finished" or not state.get("completion_code"):
        return None
    return completion.redirect_for_token(factory, token, "completion", str(state["completion_code"]))


def screenout_url(factory: sessionmaker[Session], token: str, state: Mapping[str, Any]) -> str | None:
    """The study's screen-out redirect for a timed-out or declined session (None otherwise)."""
    if state.get("status") not in completion.SCREENOUT_STATUSES:
        return None
    return completion.redirect_for_token(factory, token, "screenout")
