"""The study-data downloads and the analysis page's new tables, through the app."""

import csv
import io
import json
import zipfile

import pytest

from app.services.simulation.bot import play
from tests.web.login_helpers import log_in_as
from tests.web.test_analysis import stored_fake_run


@pytest.fixture
def played(manager, client) -> int:
    log_in_as(client)
    for algorithm, seed, mistakes in (("jpal-ha", 3, 0.0), ("jpal", 5, 0.3)):
        token, _ = manager.create_session(algorithm=algorithm, seed=seed, study_name="web")
        play(f"http://testserver/s/{token}", client=client, mistakes=mistakes, seed=seed)
    return 1  # the study's id


@pytest.mark.parametrize(
    "path",
    [
        "/dashboard/studies/1/export/bundle.zip",
        "/dashboard/export/bundle.zip",
        "/dashboard/studies/1/export/preferences.jsonl",
        "/dashboard/studies/1/analysis/tables/dunn.csv",
        "/dashboard/analysis/tables/summary.csv?runs=1",
    ],
)
def test_downloads_need_a_login(client, path):
    assert client.get(path, follow_redirects=False).status_code in (303, 401)


def test_bundle_preferences_and_tables_download(client, played):
    response = client.get(f"/dashboard/studies/{played}/export/bundle.zip")
    assert response.status_code == 200 and response.headers["content-type"] == "application/zip"
    names = zipfile.ZipFile(io.BytesIO(response.content)).namelist()
    assert {"answers.csv", "quality.csv", "datapackage.json", "study.json", "codebook.csv"} <= set(names)
    lines = client.get(f"/dashboard/studies/{played}/export/preferences.jsonl").text.splitlines()
    assert lines and all(json.loads(line)["kind"] != "episode_gate" for line in lines)
    for name in ("summary", "kruskal", "dunn", "quality", "time_to_train"):
        response = client.get(f"/dashboard/studies/{played}/analysis/tables/{name}.csv")
        assert response.status_code == 200, name
        rows = list(csv.DictReader(io.StringIO(response.text)))
        if name in ("quality", "time_to_train"):
            assert len(rows) == 2
    assert client.get(f"/dashboard/studies/{played}/analysis/tables/nope.csv").status_code == 404
    assert client.get("/dashboard/studies/99/export/bundle.zip").status_code == 404
    assert client.get("/dashboard/studies/99/analysis/tables/dunn.csv").status_code == 404
    assert client.get(f"/dashboard/studies/{played}/export/answers.csv").status_code == 200


def test_the_study_page_shows_the_new_tables(client, played):
    page = client.get(f"/dashboard/studies/{played}/analysis").text
    for marker in (
        "epsilon-table",
        "time-table",
        "quality-table",
        f"/dashboard/studies/{played}/analysis/tables/dunn.csv",
    ):
        assert marker in page
    assert "agreement" in page


def test_run_tables_download_with_effect_sizes(client, manager):
    log_in_as(client)
    first = stored_fake_run(manager, "jpal", [1, 2, 3, 4])
    second = stored_fake_run(manager, "jpal-ha", [5, 6, 7, 8])
    response = client.get(f"/dashboard/analysis/tables/dunn.csv?runs={first},{second}")
    rows = [r for r in csv.DictReader(io.StringIO(response.text)) if r["metric"] == "deaths"]
    assert [(r["group_a"], r["group_b"], r["cliffs_delta"]) for r in rows] == [("jpal", "jpal-ha", "-1")]
    page = client.get(f"/dashboard/analysis?runs={first},{second}").text
    assert "delta-table" in page and "quality-table" not in page
    assert client.get("/dashboard/analysis/tables/summary.csv").status_code == 422
    assert client.get(f"/dashboard/analysis/tables/quality.csv?runs={first}").status_code == 404
