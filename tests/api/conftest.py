import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.config import Settings
from server.core.roles import Principal, Role
from server.domain import accounts

PASSWORD = "correct horse battery"
ROLES = ("viewer", "teacher", "reviewer", "admin")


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


def add_account(client, name: str, role: str) -> dict[str, str]:
    """A new account with ``role`` (the first one made must be an admin) and the headers of a
    personal token of it."""
    with client.app.state.sessions() as session:
        account = accounts.create_account(session, name, PASSWORD, Role[role], "test")
        made = accounts.create_token(session, Principal(name, Role[role], "token", account.id), "test")
        session.commit()
    return {"Authorization": f"Bearer {made.secret}"}


@pytest.fixture
def lab(client) -> dict[str, dict[str, str]]:
    """Logins on, with one account of each role: their token headers by role (and "admin")."""
    headers = {"admin": add_account(client, "ada", "admin")}
    for role, name in (("viewer", "vera"), ("teacher", "theo"), ("reviewer", "rita")):
        headers[role] = add_account(client, name, role)
    return headers
