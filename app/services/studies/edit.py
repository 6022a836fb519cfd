"""Editing a study after it was created, until and after launch, and the log of its changes.

A study is *launched* once a participant session (not a preview) has an answer: an answer to the
agent, a refused one, a practice attempt, a consent choice or a questionnaire answer. Until then
every option can change; sessions already made (links, entry-link arrivals) are re-planned with
the new design, so every session of the study runs what the study says. After launch, only what
does not change the meaning of the data already collected stays editable (``AFTER_LAUNCH``: the
name and texts, redirects, codes, quota, inactivity, the robot timeout; pausing the entry link is
on the study page); a change to anything else is refused with the field named, rather than
versioned: a study whose sessions ran different designs is better made as a new study (its data
stay comparable within it). Every change is logged (``StudyChange``): field, old and new value,
who and when, whether it came after launch.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import sessions as stored_sessions
from app.db import study_changes as db_changes
from app.db.models import Study, StudyChange
from app.services.participant.creation import replan_session
from app.services.participant.protocol.spec import protocol_of
from app.services.studies.catalogue import StudyNotFound, balanced_assignment, study_row
from app.services.studies.form import StudyForm, StudyValidationError, validate_study
from app.services.studies.sessions import session_plan

# The study's columns an edit may change, in the form's order.
EDITABLE = (
    "name",
    "description",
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
    "completion_redirect_url",
    "max_participants",
    "count_inactive",
    "completion_code_mode",
    "fixed_completion_code",
    "screenout_redirect_url",
    "screenout_code",
    "seed_policy",
    "seed_list",
    "idle_limit_min",
    "resume_policy",
    "entry_rate_limit",
    "require_recruitment_id",
    "start_deadline_min",
    "robot_wait",
    "robot_timeout_s",
    "robot_shows_position",
)
# Editable after the first answer: they change neither what a session runs nor what its answers
# mean (texts a participant reads, where they go afterwards, who may still join). The protocol
# is, when only its consent and debrief texts change (its pages and items stay).
AFTER_LAUNCH = frozenset(
    {
        "name",
        "description",
        "completion_redirect_url",
        "max_participants",
        "count_inactive",
        "completion_code_mode",
        "fixed_completion_code",
        "screenout_redirect_url",
        "screenout_code",
        "idle_limit_min",
        "resume_policy",
        "entry_rate_limit",
        "require_recruitment_id",
        "start_deadline_min",
        "robot_timeout_s",
    }
)
# Columns copied into a session when it is made: a change re-plans the unanswered sessions.
SESSION_PLAN_FIELDS = frozenset(
    {"algorithms", "setting", "p_btfq", "p_rec", "p_atfq", "map_art", "answer_check", "atfq_state", "seed_policy"}
    | {"seed_list", "idle_limit_min", "completion_code_mode", "fixed_completion_code"}
)
# The form field that shows each column (the seed list is the form's "seeds").
FORM_FIELD = {"seed_list": "seeds", "seed_policy": "seeds"}
LOCKED_REASON = (
    "cannot change once a participant has answered: it changes what the data mean "
    "(make a new study for the new design; texts, redirects, codes, quota and inactivity stay editable)"
)


@dataclass(frozen=True)
class EditResult:
    """What an edit changed (field names, in the form's order) and how many unanswered sessions
    were re-planned with the new design."""

    changed: tuple[str, ...]
    replanned: int


def edit_study(
    factory: sessionmaker[Session],
    study_id: int,
    form: StudyForm,
    editor_id: int | None,
    editor_name: str,
    now: datetime | None = None,
) -> EditResult:
    """Apply the form to the study and log each change; ``StudyValidationError`` names every bad
    or (after launch) refused field, and then nothing changes."""
    form.links = "0"  # an edit makes no links
    design, _ = validate_study(form)
    wanted = study_row(design)
    with factory() as db, db.begin():
        study = stored_sessions.study_by_id(db, study_id, lock=True)
        if study is None:
            raise StudyNotFound(f"no study has id {study_id}")
        changed = [name for name in EDITABLE if _stored(getattr(study, name)) != _stored(getattr(wanted, name))]
        launched = db_changes.has_participant_answer(db, study_id)
        refused = _refused(study, wanted, changed) if launched else {}
        if refused:
            raise StudyValidationError(refused)
        if "name" in changed and db_changes.name_taken(db, wanted.name, study_id):
            raise StudyValidationError({"name": f"a study named {wanted.name!r} already exists"})
        for name in changed:
            db_changes.add_change(
                db,
                StudyChange(
                    study_id=study_id,
                    experimenter_id=editor_id,
                    username=editor_name,
                    field=name,
                    old=_stored(getattr(study, name)),
                    new=_stored(getattr(wanted, name)),
                    launched=launched,
                    **({"changed_at": now} if now else {}),
                ),
            )
            setattr(study, name, getattr(wanted, name))
        replanned = 0
        if not launched and SESSION_PLAN_FIELDS.intersection(changed):
            db.flush()
            replanned = _replan_sessions(db, study)
    return EditResult(tuple(changed), replanned)


def _refused(study: Study, wanted: Study, changed: Sequence[str]) -> dict[str, str]:
    """{form field: reason} for the changes refused after launch."""
    refused: dict[str, str] = {}
    for name in changed:
        if name in AFTER_LAUNCH:
            continue
        if name == "protocol" and _same_pages_and_items(study.protocol, wanted.protocol):
            continue  # only the consent or debrief text changed
        reason = LOCKED_REASON
        if name == "protocol":
            reason = "its pages and questionnaire items " + LOCKED_REASON + "; the consent and debrief texts may change"
        refused.setdefault(FORM_FIELD.get(name, name), reason)
    return refused


def _same_pages_and_items(old: dict[str, Any] | None, new: dict[str, Any] | None) -> bool:
    before, after = protocol_of(old), protocol_of(new)
    return dict(before.pages) == dict(after.pages) and before.items == after.items


def _replan_sessions(db: Session, study: Study) -> int:
    """Give every unanswered session of the (unlaunched) study the study's current design: its
    configuration, seed and opening question, as if it were made now. Returns how many."""
    sessions = [s for s in stored_sessions.sessions_of_study(db, study.id) if s.answers_count == 0]
    algorithms = balanced_assignment(study.algorithms, {}, len(sessions))  # the balance, afresh
    made: dict[str, int] = {}
    for participant_session, algorithm in zip(sessions, algorithms, strict=True):
        locked = stored_sessions.session_for_update(db, participant_session.id)
        if locked is None or locked.answers_count:  # answered meanwhile: its plan stays
            continue
        plan = session_plan(db, study, algorithm, made.get(algorithm, 0))
        made[algorithm] = made.get(algorithm, 0) + 1
        replan_session(db, locked, plan)
    return sum(made.values())


def _stored(value: Any) -> str:
    """A column's value as the log keeps it: JSON text (sorted keys, so that equal is equal)."""
    return json.dumps(value, sort_keys=True, ensure_ascii=False)


def changes_of(factory: sessionmaker[Session], study_id: int) -> list[StudyChange]:
    """The study's logged changes, oldest first (detached)."""
    with factory() as db:
        rows = list(db_changes.changes_of_study(db, study_id))
        db.expunge_all()
    return rows


def is_launched(factory: sessionmaker[Session], study_id: int) -> bool:
    with factory() as db:
        return db_changes.has_participant_answer(db, study_id)


def form_of(study: Study) -> StudyForm:
    """The study form filled with the study's stored options (for its edit page)."""
    return StudyForm(
        name=study.name,
        description=study.description,
        algorithms=list(study.algorithms),
        setting=study.setting,
        p_btfq=_number(study.p_btfq),
        p_rec=_number(study.p_rec),
        p_atfq=_number(study.p_atfq),
        map_art=study.map_art or "",
        answer_check=study.answer_check,
        completion_redirect_url=study.completion_redirect_url or "",
        links="0",
        robot_wait="on" if study.robot_wait else "",
        robot_timeout_s=str(study.robot_timeout_s),
        robot_shows_position="on" if study.robot_shows_position else "",
        atfq_state=study.atfq_state,
        language=study.language,
        max_participants="" if study.max_participants is None else str(study.max_participants),
        count_inactive="on" if study.count_inactive else "",
        completion_code_mode=study.completion_code_mode,
        fixed_completion_code=study.fixed_completion_code or "",
        screenout_redirect_url=study.screenout_redirect_url or "",
        screenout_code=study.screenout_code or "",
        seed_policy=study.seed_policy or "random",
        seeds=", ".join(str(seed) for seed in study.seed_list or ()),
        idle_limit_min=str(study.idle_limit_min),
        resume_policy=study.resume_policy,
        entry_rate_limit=str(study.entry_rate_limit),
        require_recruitment_id="on" if study.require_recruitment_id else "",
        start_deadline_min=str(study.start_deadline_min),
        protocol="" if study.protocol is None else json.dumps(study.protocol, indent=2, ensure_ascii=False),
    )


def _number(value: float | None) -> str:
    return "" if value is None else repr(value)


# The form fields an edit after launch refuses (the edit page marks them).
LOCKED_FORM_FIELDS = frozenset(FORM_FIELD.get(name, name) for name in EDITABLE if name not in AFTER_LAUNCH)
