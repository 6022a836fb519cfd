"""The one Jinja environment of the web pages (templates/), with its filters and globals.

The number filters are ``app.services.analysis.reports``' formatters, so the pages and the CLI's reports
write numbers one way.
"""

from __future__ import annotations

from fastapi.templating import Jinja2Templates

from app.languages import language_name
from app.resources import templates_dir
from app.services import analysis
from app.services.analysis import metric_label
from app.web.messages import english

TEMPLATES = Jinja2Templates(directory=templates_dir())
TEMPLATES.env.filters.update(
    number=analysis.format_number,
    pvalue=analysis.format_p_value,
    summary=analysis.format_summary,
    ci=analysis.format_summary_interval,
)
TEMPLATES.env.globals["metric_label"] = metric_label
TEMPLATES.env.globals["language_name"] = language_name
# participant-facing text (app/web/messages.py); a page in another language passes its own ``_``
TEMPLATES.env.globals["_"] = english
