"""What keeps the study entry link from being a key to other people's sessions, or a tap that
fills the quota (docs/prolific.md, "Who can resume a session").

**Resuming.** A recruitment id is not a secret: a participant's Prolific id is shown to other
studies, a sign-up sheet's numbers can be counted through, every viewer of the monitor sees them.
So an arrival that names a known id resumes that session only if

- it comes from the browser that holds the session (its entry cookie), always; or
- the study's ``resume_policy`` is ``verified`` (the default) and the arrival carries the
  platform's per-submission value matching the one stored with the session (Prolific
  ``SESSION_ID``, MTurk ``assignmentId``: made per submission, known only to the participant and
  the platform); SONA and sign-up-sheet ids have no such value, so they resume in the first
  browser only; or
- the policy is ``id``: any arrival with the id (only where ids are secret, e.g. handed out in a
  supervised lab).

``browser`` resumes in the session's own browser only. Anyone else sees a page that says to
return in the browser they started in or to contact the researcher, who can issue that
participant a new access link from the monitor. A completion code is shown under the same rule.

**Creating.** At most ``entry_rate_limit`` new sessions per client address in
``RATE_WINDOW_S`` (the address as uvicorn reports it: behind a reverse proxy the proxy must be
named by `jpal serve --forwarded-allow-ips`, else every participant shares the proxy's address
and its limit), counted in the database so that the limit holds across server processes. The
address is stored only as a hash with the study's key, and only for the window. A study may
require a recruitment id. A session that has neither an answer nor a protocol step
``start_deadline_min`` minutes after it was made frees its place in the quota (it still works if
its participant comes back).
"""

from __future__ import annotations

import hashlib
import math
from datetime import UTC, datetime, timedelta

from sqlalchemy.orm import Session

from app.db import entry as db_entry
from app.db.models import ParticipantSession, Study
from app.services.studies.recruitment import Recruitment

RESUME_POLICIES = ("verified", "browser", "id")
DEFAULT_RESUME_POLICY = "verified"
# the platform's value made per submission, which only the participant and the platform know
SUBMISSION_PARAMS = {"prolific": "SESSION_ID", "mturk": "assignmentId"}
RATE_WINDOW_S = 600
DEFAULT_RATE_LIMIT = 10  # new sessions per client address in RATE_WINDOW_S
RATE_LIMIT_RANGE = (0, 100_000)  # 0: no limit
DEFAULT_START_DEADLINE_MIN = 5
START_DEADLINE_RANGE = (1, 1440)
MAX_ARRIVAL_TOKENS = 20  # further tokens an arrival may add to one session (the experimenter's links aside)


def parse_resume_policy(value: str) -> str:
    policy = value.strip() or DEFAULT_RESUME_POLICY
    if policy not in RESUME_POLICIES:
        raise ValueError(f"the resume policy is one of {', '.join(RESUME_POLICIES)}")
    return policy


def parse_rate_limit(value: str) -> int:
    """New sessions per client address in 10 minutes: 1 to 100000; 0 or ``none`` for no limit; empty: 10."""
    text = value.strip().lower()
    if text == "none":
        return 0
    low, high = RATE_LIMIT_RANGE
    message = (
        f"the new sessions per address in 10 minutes are a whole number from 1 to {high}, or 0 (none) for no limit"
    )
    try:
        limit = int(text or str(DEFAULT_RATE_LIMIT))
    except ValueError:
        raise ValueError(message) from None
    if not low <= limit <= high:
        raise ValueError(message)
    return limit


def parse_start_deadline(value: str) -> int:
    """Minutes after which a session not started frees its place: 1 to 1440 (empty: 5)."""
    low, high = START_DEADLINE_RANGE
    message = f"the start deadline is a whole number of minutes from {low} to {high}"
    try:
        minutes = int(value.strip() or str(DEFAULT_START_DEADLINE_MIN))
    except ValueError:
        raise ValueError(message) from None
    if not low <= minutes <= high:
        raise ValueError(message)
    return minutes


def may_resume_by_id(study: Study, known: ParticipantSession, recruit: Recruitment) -> bool:
    """Whether an arrival from a browser that does not hold ``known`` may resume it (module docstring)."""
    if study.resume_policy == "id":
        return True
    if study.resume_policy != "verified" or known.platform is None:
        return False
    name = SUBMISSION_PARAMS.get(known.platform)
    if name is None:
        return False
    stored = (known.url_params or {}).get(name)
    offered = recruit.params.get(name)
    return bool(stored) and stored == offered


def client_hash(study: Study, client: str) -> str:
    """The stored form of a client address: bound to the study, and not the address itself."""
    return hashlib.sha256(f"{study.entry_key}\n{client}".encode()).hexdigest()


def creation_wait(db: Session, study: Study, client: str | None, now: datetime) -> int | None:
    """Seconds the client must wait before its next new session (None: it may make one now)."""
    if client is None or not study.entry_rate_limit:
        return None
    since = now - timedelta(seconds=RATE_WINDOW_S)
    hashed = client_hash(study, client)
    if db_entry.creations_since(db, study.id, hashed, since) < study.entry_rate_limit:
        return None
    oldest = db_entry.oldest_creation_since(db, study.id, hashed, since)
    if oldest is None:
        return None
    oldest = oldest if oldest.tzinfo else oldest.replace(tzinfo=UTC)  # SQLite: naive UTC
    return max(1, math.ceil((oldest + timedelta(seconds=RATE_WINDOW_S) - now).total_seconds()))


def count_creation(db: Session, study: Study, client: str | None, now: datetime) -> None:
    """Count a new session of the client (and forget creations outside the window)."""
    if client is None or not study.entry_rate_limit:
        return
    db_entry.prune_creations(db, study.id, now - timedelta(seconds=RATE_WINDOW_S))
    db_entry.add_creation(db, study.id, client_hash(study, client), now)


def not_started_before(study: Study, now: datetime) -> datetime:
    """Sessions made before this moment and not started no longer count toward the quota."""
    return now - timedelta(minutes=study.start_deadline_min or DEFAULT_START_DEADLINE_MIN)
