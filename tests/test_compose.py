"""compose.yaml wires the app to its PostgreSQL service (tests/e2e/test_image.py runs its app for real)."""

from pathlib import Path

import yaml
from sqlalchemy.engine import make_url

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def test_the_app_uses_the_healthy_postgresql_service_and_both_keep_their_data_in_volumes():
    compose = yaml.safe_load((PROJECT_ROOT / "compose.yaml").read_text(encoding="utf-8"))
    db, app = compose["services"]["db"], compose["services"]["app"]
    url = make_url(app["environment"]["JPAL_DATABASE_URL"].replace("${JPAL_DB_PASSWORD:-jpal}", "secret"))
    assert (url.drivername, url.host, url.database, url.username) == ("postgresql+psycopg", "db", "jpal", "jpal")
    assert (url.database, url.username) == (db["environment"]["POSTGRES_DB"], db["environment"]["POSTGRES_USER"])
    assert app["depends_on"] == {"db": {"condition": "service_healthy"}}
    assert "pg_isready" in " ".join(db["healthcheck"]["test"])
    assert app["build"]["context"] == "." and app["ports"] == ["${JPAL_PORT:-8000}:8000"]
    mounts = {volume.split(":")[0]: volume.split(":")[1] for service in (db, app) for volume in service["volumes"]}
    assert mounts == {"pgdata": "/var/lib/postgresql/data", "jpal-data": "/data"}
    assert set(compose["volumes"]) == set(mounts)
