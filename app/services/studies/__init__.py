"""A study's design and its day: the form and its checks, creating and editing a study (and
writing it down as a file), its per-session links and its entry link, who may resume a session
there, the recruitment ids, the completion and screen-out redirects, the seeds, the preview, and
the live monitor.

One module per job:

- ``form``, ``entry_terms``: the new-study form and the terms of entry, validated into a
  ``StudyDesign`` (numbers typed into it are read by ``app.form_numbers``);
- ``catalogue``: creating, listing and reading studies, their links and redirects;
- ``edit``: changing a study before and after launch; ``definition``: a study as a JSON file
  (``jpal study show|create|update``); ``preview``: "Preview as participant";
- ``entry``, ``entry_guard``, ``recruitment``, ``sessions``: the entry link (arrival, resume,
  quota, rate of creation) and what a new session of a study runs;
- ``completion``: the redirect templates; ``seeds``: the seed policy and representative seeds;
  ``monitor``: one row per session for the experimenter.

It may import ``app.core``, ``app.db`` and the packages ``participant`` (with its protocol),
``data`` (the monitor's quality flags), ``robot`` (the monitor's robot state) and
``operations``; it knows no HTTP. The web and the CLI use only the names exported here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.studies.catalogue import DEMO_STUDY as DEMO_STUDY
    from app.services.studies.catalogue import NewLink as NewLink
    from app.services.studies.catalogue import completion_url as completion_url
    from app.services.studies.catalogue import create_links as create_links
    from app.services.studies.catalogue import create_study as create_study
    from app.services.studies.catalogue import demo_links as demo_links
    from app.services.studies.catalogue import get_study as get_study
    from app.services.studies.catalogue import links_csv_data_uri as links_csv_data_uri
    from app.services.studies.catalogue import list_studies as list_studies
    from app.services.studies.catalogue import record_url_params as record_url_params
    from app.services.studies.catalogue import screenout_url as screenout_url
    from app.services.studies.definition import create_from_definition as create_from_definition
    from app.services.studies.definition import definition_text as definition_text
    from app.services.studies.definition import parse_definition as parse_definition
    from app.services.studies.definition import study_definition as study_definition
    from app.services.studies.definition import update_study as update_study
    from app.services.studies.edit import LOCKED_FORM_FIELDS as LOCKED_FORM_FIELDS
    from app.services.studies.edit import changes_of as changes_of
    from app.services.studies.edit import edit_study as edit_study
    from app.services.studies.edit import form_of as form_of
    from app.services.studies.edit import is_launched as is_launched
    from app.services.studies.entry import EntryNotFound as EntryNotFound
    from app.services.studies.entry import entry_link_of as entry_link_of
    from app.services.studies.entry import entry_url as entry_url
    from app.services.studies.entry import issue_access_link as issue_access_link
    from app.services.studies.entry import join as join_study
    from app.services.studies.entry import set_entry_state as set_entry_state
    from app.services.studies.form import ALGORITHMS as ALGORITHMS
    from app.services.studies.form import ANSWER_CHECK_MODES as ANSWER_CHECK_MODES
    from app.services.studies.form import ATFQ_STATES as ATFQ_STATES
    from app.services.studies.form import MAX_LINKS as MAX_LINKS
    from app.services.studies.form import SETTINGS as SETTINGS
    from app.services.studies.form import StudyForm as StudyForm
    from app.services.studies.form import StudyValidationError as StudyValidationError
    from app.services.studies.form import parse_link_count as parse_link_count
    from app.services.studies.form import parse_probability as parse_probability
    from app.services.studies.form import parse_protocol_field as parse_protocol_field
    from app.services.studies.form import validate_study as validate_study
    from app.services.studies.monitor import IDLE_AFTER_SECONDS as IDLE_AFTER_SECONDS
    from app.services.studies.monitor import abandon as abandon_session
    from app.services.studies.monitor import set_excluded as set_excluded
    from app.services.studies.monitor import snapshot as monitor_snapshot
    from app.services.studies.preview import create_preview as create_preview
    from app.services.studies.preview import delete_previews as delete_previews
    from app.services.studies.preview import previews_of as previews_of
    from app.services.studies.seeds import DASHBOARD_MAX_CANDIDATES as DASHBOARD_MAX_CANDIDATES
    from app.services.studies.seeds import representative_seeds as representative_seeds
    from app.services.studies.seeds import representative_seeds_bounded as representative_seeds_bounded
    from app.services.studies.sessions import effective_probabilities as effective_probabilities

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "catalogue": (
        "DEMO_STUDY",
        "NewLink",
        "completion_url",
        "create_links",
        "create_study",
        "demo_links",
        "get_study",
        "links_csv_data_uri",
        "list_studies",
        "record_url_params",
        "screenout_url",
    ),
    "definition": (
        "create_from_definition",
        "definition_text",
        "parse_definition",
        "study_definition",
        "update_study",
    ),
    "edit": (
        "LOCKED_FORM_FIELDS",
        "changes_of",
        "edit_study",
        "form_of",
        "is_launched",
    ),
    "entry": (
        "EntryNotFound",
        "entry_link_of",
        "entry_url",
        "issue_access_link",
        "join_study",
        "set_entry_state",
    ),
    "form": (
        "ALGORITHMS",
        "ANSWER_CHECK_MODES",
        "ATFQ_STATES",
        "MAX_LINKS",
        "SETTINGS",
        "StudyForm",
        "StudyValidationError",
        "parse_link_count",
        "parse_probability",
        "parse_protocol_field",
        "validate_study",
    ),
    "monitor": (
        "IDLE_AFTER_SECONDS",
        "abandon_session",
        "monitor_snapshot",
        "set_excluded",
    ),
    "preview": (
        "create_preview",
        "delete_previews",
        "previews_of",
    ),
    "seeds": (
        "DASHBOARD_MAX_CANDIDATES",
        "representative_seeds",
        "representative_seeds_bounded",
    ),
    "sessions": ("effective_probabilities",),
}
# exported under a name that says what it does: the name in its module
_SOURCE_NAMES = {"abandon_session": "abandon", "join_study": "join", "monitor_snapshot": "snapshot"}
__getattr__ = lazy_exports(__name__, _EXPORTS, _SOURCE_NAMES)


__all__ = [
    "ALGORITHMS",
    "ANSWER_CHECK_MODES",
    "ATFQ_STATES",
    "DASHBOARD_MAX_CANDIDATES",
    "DEMO_STUDY",
    "IDLE_AFTER_SECONDS",
    "LOCKED_FORM_FIELDS",
    "MAX_LINKS",
    "SETTINGS",
    "EntryNotFound",
    "NewLink",
    "StudyForm",
    "StudyValidationError",
    "abandon_session",
    "changes_of",
    "completion_url",
    "create_from_definition",
    "create_links",
    "create_preview",
    "create_study",
    "definition_text",
    "delete_previews",
    "demo_links",
    "edit_study",
    "effective_probabilities",
    "entry_link_of",
    "entry_url",
    "form_of",
    "get_study",
    "is_launched",
    "issue_access_link",
    "join_study",
    "links_csv_data_uri",
    "list_studies",
    "monitor_snapshot",
    "parse_definition",
    "parse_link_count",
    "parse_probability",
    "parse_protocol_field",
    "previews_of",
    "record_url_params",
    "representative_seeds",
    "representative_seeds_bounded",
    "screenout_url",
    "set_entry_state",
    "set_excluded",
    "study_definition",
    "update_study",
    "validate_study",
]
