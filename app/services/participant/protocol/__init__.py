"""The protocol a participant walks through: consent, instructions, practice, training,
questionnaire and debrief (docs/study-protocol.md).

One module per job:

- ``spec``: a study's protocol configuration (which pages are on, the texts, the questionnaire
  items), parsed and validated from its JSON form;
- ``markdown``: the experimenter's texts rendered as safe HTML (no raw HTML passes);
- ``practice``: the scripted practice questions on the session's map, and their checking;
- ``questionnaire``: a submitted questionnaire checked against its items;
- ``steps``: the participant's walk through the pages (consent, page visits, practice attempts,
  the questionnaire), stored in the database;
- ``assign``: giving a study created from the CLI (``jpal link --protocol FILE``) its protocol.

What the export and the analysis page show of it is theirs (``data.protocol_records``,
``analysis.questionnaire``). It is a subpackage of ``participant`` because the two need each
other: the answer path refuses answers before consent, and the pages read the session.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.participant.protocol.assign import give_protocol as give_protocol
    from app.services.participant.protocol.markdown import render_markdown as render_markdown
    from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL as EXAMPLE_PROTOCOL
    from app.services.participant.protocol.spec import MAX_SPEC_LENGTH as MAX_SPEC_LENGTH
    from app.services.participant.protocol.spec import ProtocolSpecError as ProtocolSpecError
    from app.services.participant.protocol.spec import parse_protocol_text as parse_protocol_text
    from app.services.participant.protocol.steps import PracticeAttempt as PracticeAttempt
    from app.services.participant.protocol.steps import give_consent as give_consent
    from app.services.participant.protocol.steps import page_texts as page_texts
    from app.services.participant.protocol.steps import practice_answer as practice_answer
    from app.services.participant.protocol.steps import protocol_state as protocol_state
    from app.services.participant.protocol.steps import record_visit as record_visit
    from app.services.participant.protocol.steps import submit_questionnaire as submit_questionnaire

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "assign": ("give_protocol",),
    "markdown": ("render_markdown",),
    "spec": (
        "EXAMPLE_PROTOCOL",
        "MAX_SPEC_LENGTH",
        "ProtocolSpecError",
        "parse_protocol_text",
    ),
    "steps": (
        "PracticeAttempt",
        "give_consent",
        "page_texts",
        "practice_answer",
        "protocol_state",
        "record_visit",
        "submit_questionnaire",
    ),
}
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "EXAMPLE_PROTOCOL",
    "MAX_SPEC_LENGTH",
    "PracticeAttempt",
    "ProtocolSpecError",
    "give_consent",
    "give_protocol",
    "page_texts",
    "parse_protocol_text",
    "practice_answer",
    "protocol_state",
    "record_visit",
    "render_markdown",
    "submit_questionnaire",
]
