"""The one Jinja environment of the web pages (templates/), with its filters and globals."""

from __future__ import annotations

import math
from pathlib import Path

from fastapi.templating import Jinja2Templates

from app.services.analysis import Summary
from app.services.stats import metric_label

TEMPLATE_DIR = Path(__file__).resolve().parents[2] / "templates"


def format_number(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.{digits}f}"


def format_p(value: float | None) -> str:
    if value is None:
        return "–"
    return "< 0.001" if value < 0.001 else f"{value:.3f}"


def format_summary(summary: Summary) -> str:
    return f"{format_number(summary.mean)} ± {format_number(summary.sd)}" if summary.n else "–"


def format_ci(summary: Summary) -> str:
    return f"[{format_number(summary.ci95[0])}, {format_number(summary.ci95[1])}]" if summary.ci95 else "–"


TEMPLATES = Jinja2Templates(directory=str(TEMPLATE_DIR))
TEMPLATES.env.filters.update(number=format_number, pvalue=format_p, summary=format_summary, ci=format_ci)
TEMPLATES.env.globals["metric_label"] = metric_label
