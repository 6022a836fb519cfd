import csv
import io
import re

import pytest
from argon2 import PasswordHasher
from fastapi import Request
from fastapi.responses import StreamingResponse

from app.db import sessions as stored_sessions
from app.db.models import Experimenter
from app.services.simulation.bot import play
from app.web.auth import log_in
from app.web.export import ExportFile, csv_download

EXPORT_URLS = [
    "/dashboard/studies/{study}/export/sessions.csv",
    "/dashboard/studies/{study}/export/events.csv",
    "/dashboard/studies/{study}/export/codebook.csv",
    "/dashboard/export/sessions.csv",
    "/dashboard/export/events.csv",
]


def log_in_client(client, manager) -> None:
    """Log ``client`` in as a fresh experimenter: through POST /login if the app has it, else
    through a test-only route that calls app.web.auth.log_in."""
    with manager.session_factory() as db, db.begin():
        experimenter = Experimenter(username="alice", password_hash=PasswordHasher().hash("pw"), role="admin")
        db.add(experimenter)
        db.flush()
        experimenter_id = experimenter.id
    page = client.get("/login")
    if page.status_code == 200:
        token = re.search(r'name="csrf_token" value="([^"]+)"', page.text).group(1)
        form = {"username": "alice", "password": "pw", "csrf_token": token, "next": "/dashboard"}
        assert client.post("/login", data=form, follow_redirects=False).status_code == 303
        return

    def test_login(request: Request) -> dict[str, bool]:
        with manager.session_factory() as db:
            log_in(request, request.app.state.session_factory, db.get(Experimenter, experimenter_id))
        return {"ok": True}

    client.app.add_api_route("/__test_login", test_login, methods=["POST"])
    assert client.post("/__test_login").status_code == 200


@pytest.fixture
def played(manager, client) -> tuple[int, int]:
    """(study id, session id) of a finished JPAL session."""
    token, session_id = manager.create_session(algorithm="jpal", seed=4, study_name="web", label="+1")
    play(f"http://testserver/s/{token}", client=client)
    with manager.session_factory() as db:
        return stored_sessions.session_by_id(db, session_id).study_id, session_id


def rows_of(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_pages_and_downloads_need_a_login(client, played):
    study, session = played
    for url in [u.format(study=study) for u in EXPORT_URLS] + [f"/dashboard/sessions/{session}/replay"]:
        response = client.get(url, follow_redirects=False)
        assert response.status_code == 303 and response.headers["location"].startswith("/login?next=/dashboard/")
    for url in (f"/dashboard/api/sessions/{session}/timeline", f"/dashboard/api/sessions/{session}/policy?answers=1"):
        response = client.get(url)
        assert response.status_code == 401 and response.json() == {"detail": "log in first"}


def test_study_downloads_are_csv_attachments_matching_the_database(client, manager, played):
    study, session = played
    log_in_client(client, manager)
    response = client.get(f"/dashboard/studies/{study}/export/sessions.csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    assert response.headers["content-disposition"] == f'attachment; filename="study-{study}-sessions.csv"'
    [row] = rows_of(response.text)
    assert row["session_id"] == str(session) and row["label"] == "'+1" and row["status"] == "finished"
    events = rows_of(client.get(f"/dashboard/studies/{study}/export/events.csv").text)
    with manager.session_factory() as db:
        stored = stored_sessions.events_of(db, session)
    assert [(e["seq"], e["event_type"]) for e in events] == [(str(e.seq), e.event_type) for e in stored]
    codebook = rows_of(client.get(f"/dashboard/studies/{study}/export/codebook.csv").text)
    assert {"sessions.csv", "events.csv", "answers.csv", "quality.csv", "robot_moves.csv", "questionnaire.csv"} == {
        r["file"] for r in codebook
    }


def test_all_studies_downloads_hold_every_session(client, manager, played):
    other = manager.create_session(study_name="second")[1]
    log_in_client(client, manager)
    response = client.get("/dashboard/export/sessions.csv")
    assert response.headers["content-disposition"] == 'attachment; filename="sessions.csv"'
    assert [r["session_id"] for r in rows_of(response.text)] == [str(played[1]), str(other)]
    assert {r["session_id"] for r in rows_of(client.get("/dashboard/export/events.csv").text)} == {
        str(played[1]),
        str(other),
    }


def test_bad_export_requests_are_4xx_with_one_line(client, manager, played):
    log_in_client(client, manager)
    unknown = client.get("/dashboard/studies/999/export/sessions.csv")
    assert unknown.status_code == 404 and unknown.json() == {"detail": "no study has id 999"}
    assert client.get(f"/dashboard/studies/{played[0]}/export/secrets.csv").status_code == 422
    assert client.get("/dashboard/studies/0/export/sessions.csv").status_code == 422


def test_the_download_is_a_streaming_response(client, played):
    request = Request({"type": "http", "app": client.app, "headers": []})
    response = csv_download(request, ExportFile.events, played[0])
    assert isinstance(response, StreamingResponse)


def test_the_replay_page_loads_its_own_script_and_styles(client, manager, played):
    log_in_client(client, manager)
    response = client.get(f"/dashboard/sessions/{played[1]}/replay")
    assert response.status_code == 200
    page = response.text
    assert 'src="/static/replay.js"' in page and 'href="/static/replay.css"' in page
    assert f'data-timeline-url="/dashboard/api/sessions/{played[1]}/timeline"' in page
    assert "<script>" not in page and "style=" not in page and " onclick=" not in page
    assert client.get("/static/replay.js").status_code == client.get("/static/replay.css").status_code == 200
    assert client.get("/dashboard/sessions/999/replay").status_code == 404


def test_the_replay_page_loads_the_shared_grid_drawing_before_its_own_script(client, manager, played):
    log_in_client(client, manager)
    page = client.get(f"/dashboard/sessions/{played[1]}/replay").text
    assert -1 < page.find('src="/static/grid.js"') < page.find('src="/static/replay.js"')
    assert client.get("/static/grid.js").status_code == 200


def test_timeline_and_policy_endpoints(client, manager, played):
    session = played[1]
    log_in_client(client, manager)
    timeline = client.get(f"/dashboard/api/sessions/{session}/timeline").json()
    with manager.session_factory() as db:
        assert len(timeline["frames"]) == len(stored_sessions.events_of(db, session))
    final = client.get(f"/dashboard/api/sessions/{session}/policy").json()
    assert final["answers"] == final["answers_total"] == timeline["session"]["answers_count"]
    first = client.get(f"/dashboard/api/sessions/{session}/policy?answers=0").json()
    assert first["answers"] == 0 and len(first["cells"]) == len(final["cells"]) and first != final
    live = manager._live[session]
    assert [c["probabilities"] for c in final["cells"]] == [
        live.policy.probabilities(p).tolist() for p in live.grid.free_positions()
    ]
    too_far = client.get(f"/dashboard/api/sessions/{session}/policy?answers={final['answers_total'] + 1}")
    assert too_far.status_code == 422 and "between 0 and" in too_far.json()["detail"]
    assert client.get(f"/dashboard/api/sessions/{session}/policy?answers=-1").status_code == 422
    assert client.get(f"/dashboard/api/sessions/{session}/policy?answers=x").status_code == 422
    assert client.get("/dashboard/api/sessions/999/timeline").status_code == 404
    assert client.get("/dashboard/api/sessions/999/policy").status_code == 404
