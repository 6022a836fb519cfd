"""A study with a protocol and its links, for the protocol's tests."""

from __future__ import annotations

import json
from typing import Any

from app.services.participant import SessionManager
from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL
from app.services.studies import catalogue as studies
from app.services.studies import form as study_form


def protocol_links(
    manager: SessionManager,
    protocol: dict[str, Any] | None = None,
    algorithms: tuple[str, ...] = ("jpal-ha",),
    links: int = 1,
    name: str = "protocol study",
) -> list[str]:
    """Tokens of ``links`` new sessions of a study with ``protocol`` (default: every page on)."""
    form = study_form.StudyForm(
        name=name,
        algorithms=list(algorithms),
        protocol=json.dumps(EXAMPLE_PROTOCOL if protocol is None else protocol),
        links=str(links),
    )
    design, count = study_form.validate_study(form)
    _, new_links = studies.create_study(manager.session_factory, design, count, "http://testserver")
    return [link.url.rsplit("/", 1)[1] for link in new_links]
