import re
import time

import pytest
from sqlalchemy import func, select

from app.db.models import ParticipantSession, SessionEvent, SimulationRun, SimulationTrial
from app.services.simulation.bot import play
from app.services.simulation.runs import RunRequest, create_run
from tests.web.login_helpers import log_in_as


@pytest.fixture
def csrf(client) -> str:
    return log_in_as(client)


def runs_count(manager) -> int:
    with manager.session_factory() as db:
        return db.scalar(select(func.count()).select_from(SimulationRun))


def stored_fake_run(manager, algorithm: str, deaths: list[int], optimal: list[bool] | None = None) -> int:
    """A finished run with made-up trials (fast): deaths as given, steps = 10 * deaths + 20."""
    run_id = create_run(manager.session_factory, RunRequest(algorithm, trials=len(deaths), seed=1), source="cli")
    with manager.session_factory() as db, db.begin():
        run = db.get(SimulationRun, run_id)
        run.status, run.trials_done, run.seconds = "finished", len(deaths), 1.0
        for index, value in enumerate(deaths):
            counters = {"deaths": value, "btfqs": 30 + value, "recordings": 1, "atfqs": 2, "steps": 10 * value + 20}
            counters["human_questions"] = counters["btfqs"]
            found = optimal[index] if optimal else True
            db.add(
                SimulationTrial(run_id=run_id, trial_index=index, optimal_found=found, counters=counters, seconds=0.1)
            )
    return run_id


@pytest.mark.parametrize(
    "path",
    [
        "/dashboard/simulations",
        "/dashboard/simulations/1",
        "/dashboard/simulations/1/plots/deaths.svg",
        "/dashboard/analysis?runs=1,2",
        "/dashboard/analysis/plots/deaths.svg?runs=1",
        "/dashboard/studies/1/analysis",
        "/dashboard/studies/1/analysis/plots/query_heat_map.svg",
    ],
)
def test_pages_redirect_to_the_login_without_one(client, path):
    response = client.get(path, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"].startswith("/login?next=/dashboard/")


def test_the_progress_api_answers_401_without_a_login(client):
    assert client.get("/dashboard/api/simulations/1").status_code == 401


def test_launching_needs_a_login_and_a_csrf_token(client, manager):
    form = {"algorithm": "parenting", "setting": "conservative", "trials": "2", "seed": "0"}
    assert client.post("/dashboard/simulations", data=form, follow_redirects=False).status_code in (303, 403)
    log_in_as(client)
    assert client.post("/dashboard/simulations", data=form).status_code == 403
    assert client.post("/dashboard/simulations", data={**form, "csrf_token": "forged"}).status_code == 403
    assert runs_count(manager) == 0


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("algorithm", "q-learning", "algorithm must be one of parenting, jpal, jpal-ha"),
        ("trials", "0", "trials must be within [1, 5000]"),
        ("trials", "lots", "trials must be a whole number"),
        ("seed", "-3", "seed must be within"),
        ("setting", "bold", "setting must be one of conservative, relaxed"),
    ],
)
def test_bad_launch_input_is_a_422_page_with_the_message_and_stores_nothing(
    client, manager, csrf, field, value, message
):
    form = {"algorithm": "parenting", "setting": "conservative", "trials": "2", "seed": "0", "csrf_token": csrf}
    response = client.post("/dashboard/simulations", data={**form, field: value})
    assert response.status_code == 422 and message in response.text
    assert f'value="{value}"' in response.text or f'value="{value}" selected' in response.text or field != "trials"
    assert runs_count(manager) == 0


def test_a_launched_run_finishes_in_the_background_and_its_pages_show_it(client, manager, csrf):
    form = {"algorithm": "parenting", "setting": "conservative", "trials": "2", "seed": "9", "label": "web"}
    response = client.post("/dashboard/simulations", data={**form, "csrf_token": csrf}, follow_redirects=False)
    assert response.status_code == 303
    run_id = int(re.fullmatch(r"/dashboard/simulations/(\d+)", response.headers["location"]).group(1))
    page = client.get(f"/dashboard/simulations/{run_id}")  # answers while the run is going on
    assert page.status_code == 200 and f'data-run-progress="{run_id}"' in page.text
    deadline = time.monotonic() + 60
    while (progress := client.get(f"/dashboard/api/simulations/{run_id}").json())["status"] != "finished":
        assert progress["status"] in ("queued", "running") and time.monotonic() < deadline, progress
        time.sleep(0.2)
    assert (progress["trials_done"], progress["trials"], progress["fraction"], progress["error"]) == (2, 2, 1.0, None)
    page = client.get(f"/dashboard/simulations/{run_id}").text
    assert "Table 1" in page and "training deaths" in page and 'data-status="finished"' in page
    assert f'src="/dashboard/simulations/{run_id}/plots/steps.svg"' in page
    listing = client.get("/dashboard/simulations").text
    assert f'href="/dashboard/simulations/{run_id}"' in listing and "<progress" in listing
    plot = client.get(f"/dashboard/simulations/{run_id}/plots/deaths.svg")
    assert plot.status_code == 200 and plot.headers["content-type"].startswith("image/svg+xml")
    assert plot.text.startswith("<?xml") and "<svg" in plot.text


def test_pages_have_no_inline_script_or_style(client, manager, csrf):
    run_id = stored_fake_run(manager, "jpal", [1, 2, 3])
    for path in ("/dashboard/simulations", f"/dashboard/simulations/{run_id}", f"/dashboard/analysis?runs={run_id}"):
        html = client.get(path).text
        assert "style=" not in html and "<style" not in html
        assert not re.search(r"<script(?![^>]*\bsrc=)", html) and not re.search(r"\son[a-z]+=", html)
        assert '<script src="/static/analysis.js" defer></script>' in html


def test_comparing_runs_shows_table_1_kruskal_wallis_and_dunn(client, manager, csrf):
    a = stored_fake_run(manager, "parenting", [1, 2, 3])
    b = stored_fake_run(manager, "jpal", [4, 5, 6])
    c = stored_fake_run(manager, "jpal-ha", [7, 8, 9, 100], optimal=[True, True, True, False])
    page = client.get(f"/dashboard/analysis?runs={a},{b}&runs={c}")
    assert page.status_code == 200
    text = page.text
    assert "7.200" in text  # H of ranks 1..9 in three groups of three (the non-optimal trial is left out)
    assert "parenting – jpal-ha" in text and "Holm" in text
    assert text.index(">parenting<") < text.index(">jpal<") < text.index(">jpal-ha<")
    assert "not applicable: all values are identical" in text  # recordings are 1 everywhere
    plot = client.get(f"/dashboard/analysis/plots/steps.svg?runs={a},{b},{c}&by=run")
    assert plot.status_code == 200 and plot.text.startswith("<?xml")
    by_run = client.get(f"/dashboard/analysis?runs={a},{b}&by=run").text
    assert f"#{a} parenting (conservative)" in by_run


def test_one_run_gives_a_not_applicable_test_instead_of_an_error(client, manager, csrf):
    run_id = stored_fake_run(manager, "jpal", [1, 2])
    page = client.get(f"/dashboard/analysis?runs={run_id}")
    assert page.status_code == 200 and "not applicable: needs at least two groups with data" in page.text


@pytest.mark.parametrize(
    ("path", "status"),
    [
        ("/dashboard/analysis?runs=1,x", 422),
        ("/dashboard/analysis?runs=-1", 422),
        ("/dashboard/analysis?runs=" + ",".join(str(i) for i in range(1, 30)), 422),
        ("/dashboard/analysis?runs=12345", 404),
        ("/dashboard/analysis?runs=1&by=mood", 422),
        ("/dashboard/analysis/plots/deaths.svg", 422),
        ("/dashboard/simulations/12345", 404),
        ("/dashboard/simulations/0", 422),
        ("/dashboard/simulations/99999999999999999999", 422),
        ("/dashboard/api/simulations/12345", 404),
        ("/dashboard/api/simulations/2147483648", 422),  # beyond a 32-bit id (PostgreSQL's INTEGER)
        ("/dashboard/analysis?runs=2147483648", 422),
        ("/dashboard/studies/12345/analysis", 404),
        ("/dashboard/studies/2147483648/analysis", 422),
    ],
)
def test_bad_requests_are_4xx_with_one_line(client, csrf, path, status):
    response = client.get(path)
    assert response.status_code == status and "\n" not in response.json()["detail"]


def test_unknown_plot_names_are_404(client, manager, csrf):
    run_id = stored_fake_run(manager, "jpal", [1])
    assert client.get(f"/dashboard/simulations/{run_id}/plots/secrets.svg").status_code == 404
    assert client.get(f"/dashboard/analysis/plots/recordings.svg?runs={run_id}").status_code == 404


def test_the_analysis_page_without_runs_points_to_the_simulations(client, csrf):
    page = client.get("/dashboard/analysis")
    assert page.status_code == 200 and 'href="/dashboard/simulations"' in page.text


def test_a_study_analysis_uses_its_finished_sessions_and_leaves_excluded_ones_out(client, manager, csrf):
    token, _ = manager.create_session(study_name="pilot", algorithm="parenting", seed=3)
    play(f"http://testserver/s/{token}", client=client)
    token, _ = manager.create_session(study_name="pilot", algorithm="jpal", seed=3)
    play(f"http://testserver/s/{token}", client=client, max_answers=6)  # still running
    token, excluded_id = manager.create_session(study_name="pilot", algorithm="jpal-ha", seed=4)
    play(f"http://testserver/s/{token}", client=client, max_answers=3)
    with manager.session_factory() as db, db.begin():
        db.get(ParticipantSession, excluded_id).excluded = True
        study_id = db.get(ParticipantSession, excluded_id).study_id
        served = db.scalars(
            select(SessionEvent).where(
                SessionEvent.event_type == "query_served", SessionEvent.session_id != excluded_id
            )
        ).all()
    page = client.get(f"/dashboard/studies/{study_id}/analysis")
    assert page.status_code == 200
    assert "3 sessions, 1 finished and in the analysis" in page.text and "1 excluded" in page.text
    assert ">parenting<" in page.text and ">jpal<" in page.text and ">jpal-ha<" not in page.text

    from app.services.analysis import study as study_analysis

    counts, grid = study_analysis.query_counts(manager.session_factory, study_id)
    assert grid.shape == (7, 9)
    assert counts.sum() == sum(1 for e in served if "position" in e.payload) > 0
    groups, not_optimal = study_analysis.finished_groups(manager.session_factory, study_id)
    assert {name: len(rows) for name, rows in groups.items()} == {"parenting": 1, "jpal": 0}
    assert groups["parenting"][0]["deaths"] >= 0 and not_optimal == {"parenting": 0, "jpal": 0}
    times = study_analysis.response_times(manager.session_factory, study_id)
    assert {"episode_gate", "pair", "justified_pair"} <= set(times) and "hypothetical" not in times
    assert [name.split()[1] for name in study_analysis.greedy_returns(manager.session_factory, study_id)] == [
        "parenting"
    ]
    progress = study_analysis.questions_by_steps(manager.session_factory, study_id)
    assert [name.split()[1] for name in progress] == ["parenting", "jpal"]
    steps, questions = progress[next(iter(progress))][-1]
    assert steps == groups["parenting"][0]["steps"] and questions == groups["parenting"][0]["human_questions"]
    for name in ("response_times", "query_heat_map", "greedy_returns", "questions_by_steps", "deaths"):
        plot = client.get(f"/dashboard/studies/{study_id}/analysis/plots/{name}.svg")
        assert plot.status_code == 200 and plot.headers["content-type"].startswith("image/svg+xml"), name
    assert client.get(f"/dashboard/studies/{study_id}/analysis/plots/nothing.svg").status_code == 404


def test_the_experimenter_sets_the_studys_quality_thresholds_and_the_flag_follows(client, manager, csrf):
    token, session_id = manager.create_session(study_name="thresholds", algorithm="jpal", seed=3)
    # the bot stands in for a person (unmarked) who answers in about 1 ms
    play(f"http://testserver/s/{token}", client=client, max_answers=8, simulated=False)
    with manager.session_factory() as db:
        study_id = db.get(ParticipantSession, session_id).study_id
    monitor_url = f"/dashboard/api/studies/{study_id}/monitor"
    assert "under 300 ms" in client.get(monitor_url).json()["sessions"][0]["quality_flag"]
    form = {"csrf_token": csrf, "fast_ms": "0", "pause_ms": "30000", "min_agreement": "0.5", "max_fast_share": "0.25"}
    saved = client.post(f"/dashboard/studies/{study_id}/quality-thresholds", data=form, follow_redirects=False)
    assert saved.status_code == 303 and saved.headers["location"].endswith("/analysis#quality")
    assert client.get(monitor_url).json()["sessions"][0]["quality_flag"] is None  # nothing is under 0 ms
    page = client.get(f"/dashboard/studies/{study_id}/analysis").text
    assert "under 0 ms" in page and "every pause over 30 s" in page and 'value="30000"' in page
    quality_csv = client.get(f"/dashboard/studies/{study_id}/export/quality.csv").text.splitlines()
    header, row = quality_csv[0].split(","), quality_csv[1].split(",")
    assert dict(zip(header, row, strict=True))["fast_ms"] == "0"
    bad = client.post(f"/dashboard/studies/{study_id}/quality-thresholds", data={**form, "fast_ms": "soon"})
    assert bad.status_code == 422 and "fast_ms: &#39;soon&#39; is not a number" in bad.text
    assert client.get(monitor_url).json()["sessions"][0]["quality_flag"] is None  # the bad form stored nothing
    too_big = client.post(f"/dashboard/studies/{study_id}/quality-thresholds", data={**form, "min_agreement": "2"})
    assert too_big.status_code == 422 and "min_agreement: 2.0 is outside 0.0 to 1.0" in too_big.text


def test_every_table_of_a_study_analysis_page_links_its_csv(client, manager, csrf):
    token, _ = manager.create_session(study_name="tables", algorithm="parenting", seed=3)
    play(f"http://testserver/s/{token}", client=client, max_answers=4)
    with manager.session_factory() as db:
        study_id = db.scalar(select(ParticipantSession.study_id))
    page = client.get(f"/dashboard/studies/{study_id}/analysis").text
    # each table is followed, before the next one, by its download
    after_each_table = [part.split("<table")[0] for part in page.split("</table>")[1:]]
    found = [re.search(r'<p class="table-download"><a href="([^"]+)"', part) for part in after_each_table]
    assert len(found) > 5 and all(found), [part[:200] for part in after_each_table]
    for link in [match.group(1) for match in found if match]:
        download = client.get(link.replace("&amp;", "&"))
        assert download.status_code == 200 and download.headers["content-type"].startswith("text/csv"), link


def test_a_runs_table_1_downloads_from_its_page(client, manager, csrf):
    run_id = stored_fake_run(manager, "jpal", [1, 2], optimal=[True, False])
    page = client.get(f"/dashboard/simulations/{run_id}").text
    [link] = re.findall(r'<p class="table-download"><a href="([^"]+)"', page)
    rows = client.get(link).text.splitlines()
    assert rows[0].endswith(",n,not_optimal") and rows[1].startswith("deaths,jpal,")
    assert [r.split(",")[-2:] for r in rows[1:]] == [["1", "1"]] * (len(rows) - 1)


def test_a_study_analysis_shows_its_human_model_and_downloads_it(client, manager, csrf):
    from app.services.planning.model import model_from_json

    token, _ = manager.create_session(study_name="modelled", algorithm="parenting", seed=3)
    play(f"http://testserver/s/{token}", client=client, mistakes=0.2, seed=5)
    with manager.session_factory() as db:
        study_id = db.scalar(select(ParticipantSession.study_id))
    page = client.get(f"/dashboard/studies/{study_id}/analysis").text
    assert "Human model" in page and "other move" in page
    download = client.get(f"/dashboard/studies/{study_id}/analysis/human-model.json")
    assert download.status_code == 200 and download.headers["content-type"].startswith("application/json")
    model = model_from_json(download.json())
    assert model.source["study"] == "modelled" and model.kinds["pair"].answers
    assert client.get("/dashboard/studies/999/analysis/human-model.json").status_code == 404
