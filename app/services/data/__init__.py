"""What leaves the database as files, and the replays behind them: the CSV and Parquet tables
(one column definition for the header, the codebook and the table schema), the bundle zip, the
answers table, the preference pairs (JSONL) and a session's replay.

One module per job: ``columns`` and ``export_columns`` (the columns), ``export`` (the rows of
each table), ``answers_table`` (one row per answer), ``quality`` (each session's agreement with
the simulated human and its time to train, from its answers; the monitor flags it too),
``protocol_records`` (the protocol's pages, practice and questionnaire answers as rows),
``parquet_tables``, ``bundle`` (the zip
with its Frictionless schema), ``preferences`` (the agents replayed into preference pairs),
``replay`` (a stored session played back step by step) and ``files`` (what ``jpal
export`` writes).

It may import ``app.core``, ``app.db`` and the package ``participant`` (with its protocol);
it knows no HTTP. The web
and the CLI use only the names exported here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.data.bundle import bundle_chunks as bundle_chunks
    from app.services.data.export import csv_chunks as csv_chunks
    from app.services.data.export import event_records as event_records
    from app.services.data.export import export_files as export_files
    from app.services.data.export import session_records as session_records
    from app.services.data.export import study_label as study_label
    from app.services.data.files import run_export as run_export
    from app.services.data.preferences import jsonl_chunks as jsonl_chunks
    from app.services.data.preferences import preference_records as preference_records
    from app.services.data.quality import THRESHOLD_LABELS as THRESHOLD_LABELS
    from app.services.data.quality import ThresholdsInvalid as ThresholdsInvalid
    from app.services.data.quality import parse_thresholds as parse_thresholds
    from app.services.data.quality import set_study_thresholds as set_study_thresholds
    from app.services.data.quality import study_thresholds as study_thresholds
    from app.services.data.replay import PolicyReplayer as PolicyReplayer
    from app.services.data.replay import policy_ascii as policy_ascii
    from app.services.data.replay import summary_of as summary_of
    from app.services.data.replay import timeline as timeline
    from app.services.data.replay import timeline_lines as timeline_lines

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "bundle": ("bundle_chunks",),
    "export": (
        "csv_chunks",
        "event_records",
        "export_files",
        "session_records",
        "study_label",
    ),
    "files": ("run_export",),
    "preferences": (
        "jsonl_chunks",
        "preference_records",
    ),
    "quality": (
        "THRESHOLD_LABELS",
        "ThresholdsInvalid",
        "parse_thresholds",
        "set_study_thresholds",
        "study_thresholds",
    ),
    "replay": (
        "PolicyReplayer",
        "policy_ascii",
        "summary_of",
        "timeline",
        "timeline_lines",
    ),
}
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "THRESHOLD_LABELS",
    "PolicyReplayer",
    "ThresholdsInvalid",
    "bundle_chunks",
    "csv_chunks",
    "event_records",
    "export_files",
    "jsonl_chunks",
    "parse_thresholds",
    "policy_ascii",
    "preference_records",
    "run_export",
    "session_records",
    "set_study_thresholds",
    "study_label",
    "study_thresholds",
    "summary_of",
    "timeline",
    "timeline_lines",
]
