import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.config import Settings


def make_client(tmp_path, **settings):
    """A client on a fresh data dir; no 3D view unless a test asks for one (it needs a free port)."""
    return TestClient(create_app(Settings(data_dir=tmp_path / "data", **{"view": False, **settings})))


@pytest.fixture
def client(tmp_path):
    with make_client(tmp_path, workers=0) as c:
        yield c
