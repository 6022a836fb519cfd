"""Access lines in text and JSON carry the same fields, the client's well-formed request id is
kept, and records written while a request is handled carry its id (app.logs, access_log)."""

from __future__ import annotations

import json
import logging

import pytest

from app import logs

FIELDS = ("request_id", "worker", "method", "route", "status", "latency_ms")


@pytest.fixture
def access_records(client, caplog):
    caplog.set_level(logging.INFO, logger="jpal.access")
    handler_filter = logs.RequestContext()
    caplog.handler.addFilter(handler_filter)
    yield caplog
    caplog.handler.removeFilter(handler_filter)


def test_text_and_json_lines_carry_the_same_fields(client, access_records):
    assert client.get("/health", headers={"X-Request-ID": "proxy-7f.1"}).headers["x-request-id"] == "proxy-7f.1"
    [record] = [r for r in access_records.records if r.name == "jpal.access"]
    as_json = json.loads(logs.JsonLines().format(record))
    text = logs.TextLines().format(record)
    assert {"time", "level", "logger", "message", *FIELDS} <= set(as_json)
    for field in FIELDS:
        assert f" {field}={as_json[field]}" in text, (field, text)
    assert as_json["request_id"] == "proxy-7f.1" and as_json["route"] == "/health" and as_json["status"] == 200
    assert text.split(" ", 2)[1] == "INFO" and as_json["level"] == "info"


@pytest.mark.parametrize("sent", ["x" * 65, "a b", "id;drop=1", ""])
def test_a_malformed_request_id_is_replaced(client, sent):
    answered = client.get("/health", headers={"X-Request-ID": sent}).headers["x-request-id"]
    assert answered != sent and len(answered) == 16


def test_websocket_frames_from_the_library_are_dropped_below_warning():
    drop = logs.NoLibraryDebug()
    frame = logging.LogRecord(
        "uvicorn.error", logging.DEBUG, "/venv/site-packages/websockets/protocol.py", 1, "< TEXT %r", ("k",), None
    )
    ours = logging.LogRecord(
        "jpal.events", logging.DEBUG, "/srv/app/services/operations/telemetry.py", 1, "x", (), None
    )
    assert not drop.filter(frame) and drop.filter(ours)
    frame.levelno = logging.WARNING
    assert drop.filter(frame)
