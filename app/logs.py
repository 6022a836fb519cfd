"""Log lines of ``jpal serve``: text for a terminal, or one JSON object per line for a collector
(``--log-format json``). Both write the same fields: time, level, logger, message, then every
field of the record (access lines: request_id, worker, method, route, status, latency_ms; the
app's events: event, session_id, ...) — JSON as keys, text as ``key=value`` after the message.
A record written while a request is handled carries that request's id and the worker's name.
Libraries that could log request contents (SQL parameters, form fields, WebSocket frames with a
robot's key) stay at WARNING whatever the level."""

from __future__ import annotations

import json
import logging
import sys
from contextvars import ContextVar
from datetime import UTC, datetime
from pathlib import Path
from typing import Literal

LogFormat = Literal["text", "json"]
# websockets and wsproto log every frame at DEBUG (a robot's hello holds its key): kept at
# WARNING, and NoLibraryDebug drops the frames websockets writes to uvicorn's own logger.
QUIET_LIBRARIES = (
    "sqlalchemy",
    "multipart",
    "python_multipart",
    "httpx",
    "httpcore",
    "asyncio",
    "alembic",
    "websockets",
    "wsproto",
)
# The request being handled (set by app.web.access_log) and this process's worker name: copied
# onto every record written meanwhile, so an event line can be matched with its access line.
REQUEST_ID: ContextVar[str | None] = ContextVar("jpal_request_id", default=None)
WORKER: ContextVar[str | None] = ContextVar("jpal_worker", default=None)
# what every LogRecord has: anything else on a record was passed as ``extra`` and is a field
_STANDARD = set(vars(logging.LogRecord("", 0, "", 0, "", (), None))) | {
    "message",
    "asctime",
    "taskName",
    "color_message",
}


class NoLibraryDebug(logging.Filter):
    """Drops what the websockets library writes below WARNING. uvicorn hands it its own logger
    (``uvicorn.error``), and at DEBUG it logs every frame with a preview of its text (a robot's
    hello: most of its key), so the logger's name cannot keep it out: the code's location does."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.WARNING or "websockets" not in Path(record.pathname).parts


class RequestContext(logging.Filter):
    """Adds the current request's id and the worker to a record that does not carry them."""

    def filter(self, record: logging.LogRecord) -> bool:
        for field, variable in (("request_id", REQUEST_ID), ("worker", WORKER)):
            value = variable.get()
            if value is not None and not hasattr(record, field):
                setattr(record, field, value)
        return True


def fields_of(record: logging.LogRecord) -> dict[str, object]:
    """time, level, logger, message, then the record's own fields (``extra``), in that order."""
    line: dict[str, object] = {
        "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
        "level": record.levelname.lower(),
        "logger": record.name,
        "message": record.getMessage(),
    }
    line.update({key: value for key, value in vars(record).items() if key not in _STANDARD})
    return line


class JsonLines(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        line = fields_of(record)
        if record.exc_info:
            line["error"] = self.formatException(record.exc_info)
        return json.dumps(line, default=str)


class TextLines(logging.Formatter):
    """``TIME LEVEL LOGGER: MESSAGE key=value ...``: the JSON format's fields, for a terminal."""

    def format(self, record: logging.LogRecord) -> str:
        line = fields_of(record)
        head = f"{line.pop('time')} {str(line.pop('level')).upper()} {line.pop('logger')}: {line.pop('message')}"
        text = " ".join([head, *(f"{key}={_text_value(value)}" for key, value in line.items())])
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        return text


def _text_value(value: object) -> str:
    shown = str(value)
    return json.dumps(shown) if not shown or any(c.isspace() or c in '"=' for c in shown) else shown


def configure(level: str = "info", log_format: LogFormat = "text") -> None:
    """One handler on stderr for the root logger (uvicorn's loggers propagate to it)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonLines() if log_format == "json" else TextLines())
    handler.addFilter(NoLibraryDebug())
    handler.addFilter(RequestContext())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    logging.captureWarnings(True)  # a library's warning is a record too (JSON mode: nothing but records)
    root.setLevel(level.upper())
    for name in ("uvicorn", "uvicorn.error"):
        logging.getLogger(name).handlers.clear()
        logging.getLogger(name).propagate = True
    logging.getLogger("uvicorn.access").disabled = True  # app.web.access_log writes the access lines
    for name in QUIET_LIBRARIES:
        logging.getLogger(name).setLevel(max(logging.WARNING, root.level))


def announce(message: str, log_format: LogFormat, **fields: object) -> None:
    """A line of ``jpal serve``'s banner (where it serves, which database): on stdout for a
    terminal, or in JSON mode a record of logger ``jpal.serve`` in the log stream whatever the
    level (a collector sees the start of each server). Never for a secret: the demo's links and
    password are echoed to the terminal by the caller and never reach the log stream."""
    if log_format != "json":
        print(message, flush=True)  # the terminal banner (stdout), as typer.echo would
        return
    logger = logging.getLogger("jpal.serve")
    record = logger.makeRecord(logger.name, logging.INFO, __file__, 0, message, (), None, extra=fields)
    for handler in logging.getLogger().handlers:
        handler.handle(record)
