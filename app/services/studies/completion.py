"""Completion and screen-out redirects: URL templates filled in per session.

A redirect URL may name ``{code}`` (the completion or screen-out code) and any recruitment
parameter stored with the session (``{PROLIFIC_PID}``, ``{STUDY_ID}``, ``{SESSION_ID}``, ...,
``app.services.studies.recruitment.RECRUITMENT_PARAMS``); each is replaced URL-encoded (a missing one by
nothing). The query string is rebuilt parameter by parameter: a name given twice keeps its first
value, and when the template does not place ``{code}`` itself, the code goes into ``cc`` (replacing
a ``cc`` the template has, never adding a second one), as redirects did before templates.

A study's completion code is random per session (the default) or one fixed code for everyone
(what Prolific checks).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from urllib.parse import parse_qsl, quote, urlencode, urlsplit, urlunsplit

from sqlalchemy.orm import Session, sessionmaker

from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, Study
from app.services.participant.tokens import hash_token
from app.services.participant.transactions import transaction
from app.services.studies.recruitment import RECRUITMENT_PARAMS

CODE_PARAM = "cc"
CODE_MODES = ("random", "fixed")
MAX_URL_LENGTH = 2000
MAX_CODE_LENGTH = 32
TEMPLATE_NAMES = ("code", *RECRUITMENT_PARAMS)
_PLACEHOLDER = re.compile(r"\{([^{}]*)\}")
# the statuses whose page offers the screen-out redirect (a full study's page does too)
SCREENOUT_STATUSES = ("timed_out", "declined")
_CODE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")


def parse_redirect_template(value: str, field: str = "redirect") -> str | None:
    """An absolute http(s) URL whose placeholders are all known; empty means none (None)."""
    url = value.strip()
    if not url:
        return None
    if len(url) > MAX_URL_LENGTH or any(c.isspace() or ord(c) < 32 for c in url):
        raise ValueError(f"a URL has at most {MAX_URL_LENGTH} characters and no spaces")
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname or "{" in parts.netloc:
        raise ValueError(f"the {field} must be an http:// or https:// URL")
    unknown = [name for name in _PLACEHOLDER.findall(url) if name not in TEMPLATE_NAMES]
    if unknown:
        raise ValueError(
            f"unknown placeholder {{{unknown[0][:40]}}}; use {', '.join('{' + n + '}' for n in TEMPLATE_NAMES)}"
        )
    if _PLACEHOLDER.sub("", url).count("{") or _PLACEHOLDER.sub("", url).count("}"):
        raise ValueError("a brace belongs to a placeholder such as {code}")
    return url


def parse_code_mode(value: str) -> str:
    if value not in CODE_MODES:
        raise ValueError(f"the completion code is one of {', '.join(CODE_MODES)}")
    return value


def parse_code(value: str, what: str = "code") -> str | None:
    """A code typed by the experimenter: 1 to 32 letters, digits, - or _; empty means none."""
    code = value.strip()
    if not code:
        return None
    if not _CODE.match(code):
        raise ValueError(f"a {what} has 1 to {MAX_CODE_LENGTH} letters, digits, - or _")
    return code


def render_redirect(template: str, code: str | None, params: Mapping[str, str]) -> str:
    """``template`` with its placeholders filled in (URL-encoded) and its query merged."""
    values = {**{name: params.get(name, "") for name in RECRUITMENT_PARAMS}, "code": code or ""}

    def fill(text: str, encode: bool) -> str:
        return _PLACEHOLDER.sub(
            lambda m: quote(values.get(m.group(1), ""), safe="") if encode else values.get(m.group(1), ""), text
        )

    parts = urlsplit(template)
    merged: dict[str, str] = {}
    for name, value in parse_qsl(parts.query, keep_blank_values=True):
        merged.setdefault(name, fill(value, encode=False))  # urlencode encodes it below
    if code and "{code}" not in template:
        merged[CODE_PARAM] = code
    return urlunsplit(
        parts._replace(
            path=fill(parts.path, encode=True), query=urlencode(merged), fragment=fill(parts.fragment, encode=True)
        )
    )


def completion_redirect(study: Study, participant_session: ParticipantSession, code: str | None = None) -> str | None:
    if not study.completion_redirect_url:
        return None
    return render_redirect(
        study.completion_redirect_url, code or participant_session.completion_code, participant_session.url_params or {}
    )


def screenout_redirect(study: Study, params: Mapping[str, str]) -> str | None:
    if not study.screenout_redirect_url:
        return None
    return render_redirect(study.screenout_redirect_url, study.screenout_code, params)


def redirect_for_token(factory: sessionmaker[Session], token: str, kind: str, code: str | None = None) -> str | None:
    """The session's completion (``kind`` "completion", with ``code`` or the session's own) or
    screen-out redirect, filled in."""
    with transaction(factory, read_only=True) as db:
        participant_session = stored_sessions.session_by_token_hash(db, hash_token(token))
        study = stored_sessions.study_by_id(db, participant_session.study_id) if participant_session else None
        if participant_session is None or study is None:
            return None
        if kind == "completion":
            return completion_redirect(study, participant_session, code)
        return screenout_redirect(study, participant_session.url_params or {})
