"""The one Jinja environment of the web pages (templates/), with its filters and globals.

The number filters are ``app.services.reports``' formatters, so the pages and the CLI's reports
write numbers one way.
"""

from __future__ import annotations

from pathlib import Path

from fastapi.templating import Jinja2Templates

from app.services import reports
from app.services.group_statistics import metric_label

TEMPLATE_DIR = Path(__file__).resolve().parents[2] / "templates"

TEMPLATES = Jinja2Templates(directory=str(TEMPLATE_DIR))
TEMPLATES.env.filters.update(
    number=reports.format_number,
    pvalue=reports.format_p_value,
    summary=reports.format_summary,
    ci=reports.format_summary_interval,
)
TEMPLATES.env.globals["metric_label"] = metric_label
