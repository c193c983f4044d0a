import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.config import Settings


def make_client(tmp_path, raise_server_exceptions=True, **settings):
    """A client on a fresh data dir; no 3D view unless a test asks for one (it needs a free port).
    ``raise_server_exceptions=False`` gives a server error as the 500 a client would see."""
    app = create_app(Settings(data_dir=tmp_path / "data", **{"view": False, **settings}))
    # base_url: a Host the server answers
    return TestClient(app, base_url="http://127.0.0.1", raise_server_exceptions=raise_server_exceptions)


@pytest.fixture(autouse=True)
def _on_both_databases(database):
    """Every API and job test runs on SQLite and on PostgreSQL."""


@pytest.fixture
def client(tmp_path):
    with make_client(tmp_path, workers=0) as c:
        yield c
