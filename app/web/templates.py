"""The one Jinja environment of the web pages (templates/), with its filters and globals.

The number filters are ``app.services.reports``' formatters, so the pages and the CLI's reports
write numbers one way.
"""

from __future__ import annotations

from fastapi.templating import Jinja2Templates

from app.languages import language_name
from app.resources import templates_dir
from app.services import reports
from app.services.group_statistics import metric_label
from app.web.messages import english

TEMPLATES = Jinja2Templates(directory=templates_dir())
TEMPLATES.env.filters.update(
    number=reports.format_number,
    pvalue=reports.format_p_value,
    summary=reports.format_summary,
    ci=reports.format_summary_interval,
)
TEMPLATES.env.globals["metric_label"] = metric_label
TEMPLATES.env.globals["language_name"] = language_name
# participant-facing text (app/web/messages.py); a page in another language passes its own ``_``
TEMPLATES.env.globals["_"] = english
