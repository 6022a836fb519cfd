import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread() -> None:
    # As in the simulation workers: results must not depend on the thread count.
    torch.set_num_threads(1)


@pytest.fixture
def database_url(tmp_path) -> str:
    """A fresh SQLite file migrated to the newest schema, as `jpal serve` would."""
    from app.db.migrate import upgrade_to_head

    url = f"sqlite:///{tmp_path / 'test.sqlite3'}"
    upgrade_to_head(url)
    return url


@pytest.fixture
def manager(database_url):
    from app.db.engine import make_engine, make_session_factory
    from app.services.sessions import SessionManager

    engine = make_engine(database_url)
    yield SessionManager(make_session_factory(engine))
    engine.dispose()


@pytest.fixture
def client(manager, tmp_path):
    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.web.app import create_app

    settings = Settings(data_dir=tmp_path, base_url="http://testserver")
    with TestClient(create_app(settings, manager)) as test_client:
        yield test_client
