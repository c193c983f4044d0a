"""Accounts, sessions and tokens (issue: a lab of people)."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select, update

from server.domain import accounts
from storage.models import Account, LoginSession
from tests.api.conftest import PASSWORD, ROLES, add_account, make_client
from tests.api.factories import demo_body


def sign_in(client, name: str, password: str = PASSWORD) -> dict[str, str]:
    """Sign ``client`` in as ``name`` (its cookie jar keeps the session); the CSRF header."""
    answer = client.post("/api/auth/login", json={"name": name, "password": password})
    assert answer.status_code == 200, answer.text
    return {"X-CSRF-Token": answer.json()["csrf"]}


def test_without_accounts_the_server_is_one_local_users_and_the_first_account_turns_logins_on(client):
    state = client.get("/api/auth/state").json()
    assert state["logins"] is False and state["user"] == {"name": "local", "role": "admin", "via": "local"}
    demo = client.post("/api/demos", json=demo_body())
    assert demo.status_code == 201 and demo.json()["created_by"] == "local"
    first = {"name": "ada", "password": PASSWORD, "role": "teacher"}
    assert client.post("/api/accounts", json=first).status_code == 422  # the first must be an admin
    assert client.post("/api/accounts", json={**first, "role": "admin"}).status_code == 201
    assert client.get("/api/auth/state").json() == {"logins": True, "user": None, "csrf": None, "roles": list(ROLES)}
    assert client.get("/api/demos").status_code == 401  # reads too, now
    assert client.post("/api/demos", json=demo_body(samples=70)).status_code == 401
    assert client.get("/api/health").status_code == 200  # but not whether the server is up


def test_a_browser_signs_in_and_its_writes_need_the_csrf_token(client, lab):
    csrf = sign_in(client, "theo")
    cookie = client.cookies.get("teachbench_session")
    assert cookie and cookie not in repr(client.get("/api/auth/state").json())
    assert client.get("/api/auth/state").json()["user"] == {"name": "theo", "role": "teacher", "via": "session"}
    forged = client.post("/api/demos", json=demo_body())  # what a cross-site form could send: the cookie alone
    assert forged.status_code == 403 and forged.json()["code"] == "csrf"
    assert client.post("/api/demos", json=demo_body(), headers={"X-CSRF-Token": "guess"}).status_code == 403
    made = client.post("/api/demos", json=demo_body(), headers=csrf)
    assert made.status_code == 201 and made.json()["created_by"] == "theo"
    with client.app.state.sessions() as session:
        stored = session.scalars(select(LoginSession)).one()
        assert stored.secret_sha256 == accounts.sha256(cookie) and cookie not in stored.secret_sha256


def test_the_session_cookie_is_http_only_and_same_site_strict(client, lab):
    answer = client.post("/api/auth/login", json={"name": "theo", "password": PASSWORD})
    cookie = answer.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=strict" in cookie and "path=/" in cookie


def test_a_wrong_password_and_an_unknown_name_get_one_answer(client, lab):
    wrong = client.post("/api/auth/login", json={"name": "theo", "password": "not it at all"})
    unknown = client.post("/api/auth/login", json={"name": "nobody", "password": "not it at all"})
    assert wrong.status_code == unknown.status_code == 401 and wrong.json() == unknown.json()


def test_logout_ends_the_session_for_good(client, lab):
    csrf = sign_in(client, "theo")
    cookie = client.cookies.get("teachbench_session")
    assert client.post("/api/auth/logout", headers=csrf).status_code == 200
    client.cookies.set("teachbench_session", cookie)  # a copy kept of the cookie does not come back to life
    answer = client.get("/api/demos")
    assert answer.status_code == 401 and answer.json()["code"] == "session_ended"


def test_an_idle_session_ends(client, lab):
    sign_in(client, "theo")
    assert client.get("/api/demos").status_code == 200
    idle = timedelta(minutes=client.app.state.settings.session_idle_minutes + 1)
    with client.app.state.sessions() as session, session.begin():
        row = session.scalars(select(LoginSession)).one()
        session.execute(update(LoginSession).values(last_seen_at=row.last_seen_at - idle))
    assert client.get("/api/demos").status_code == 401


def test_a_revoked_token_is_refused_at_once_and_a_token_is_never_above_its_owner(client, lab):
    made = client.post("/api/tokens", json={"name": "bridge"}, headers=lab["teacher"])
    assert made.status_code == 201 and made.json()["role"] == "teacher" and made.json()["owner"] == "theo"
    bridge = {"Authorization": f"Bearer {made.json()['token']}"}
    assert client.post("/api/demos", json=demo_body(), headers=bridge).status_code == 201
    above = client.post("/api/tokens", json={"name": "up", "role": "reviewer"}, headers=lab["teacher"])
    assert above.status_code == 403
    revoked = client.delete(f"/api/tokens/{made.json()['id']}", headers=lab["teacher"])
    assert revoked.status_code == 200 and revoked.json()["revoked_at"]
    answer = client.post("/api/demos", json=demo_body(samples=80), headers=bridge)
    assert answer.status_code == 401 and answer.json()["code"] == "bad_token"
    listed = client.get("/api/tokens", headers=lab["teacher"]).json()
    assert all("token" not in t for t in listed)  # the secret is shown once, at creation


def test_a_lowered_or_disabled_account_loses_its_rights_at_once(client, lab):
    with client.app.state.sessions() as session:
        rita = session.scalars(select(Account).where(Account.name == "rita")).one().id
    job = {"kind": "augment", "params": {}}
    assert client.post("/api/jobs/estimate", json=job, headers=lab["reviewer"]).status_code != 403
    lowered = client.patch(f"/api/accounts/{rita}", json={"role": "viewer"}, headers=lab["admin"])
    assert lowered.status_code == 200
    assert client.post("/api/jobs", json=job, headers=lab["reviewer"]).status_code == 403  # her token acts as a viewer
    client.patch(f"/api/accounts/{rita}", json={"disabled": True}, headers=lab["admin"])
    assert client.get("/api/demos", headers=lab["reviewer"]).status_code == 401


def test_the_last_admin_stays_one(client, lab):
    with client.app.state.sessions() as session:
        ada = session.scalars(select(Account).where(Account.name == "ada")).one().id
    refused = client.patch(f"/api/accounts/{ada}", json={"role": "reviewer"}, headers=lab["admin"])
    assert refused.status_code == 409 and refused.json()["code"] == "last_admin"


def test_passwords_are_stored_as_argon2_hashes_only(client, lab):
    with client.app.state.sessions() as session:
        stored = session.scalars(select(Account.password_hash)).all()
    assert all(h.startswith("$argon2id$") and PASSWORD not in h for h in stored)


def test_the_bootstrap_token_is_an_admin_that_can_open_a_lab(tmp_path):
    with make_client(tmp_path, workers=0, token="bootstrap-secret") as client:
        assert client.post("/api/demos", json=demo_body()).status_code == 401  # writes need the token
        assert client.get("/api/demos").status_code == 200  # reads do not, until accounts exist
        boot = {"Authorization": "Bearer bootstrap-secret"}
        made = client.post("/api/accounts", json={"name": "ada", "password": PASSWORD, "role": "admin"}, headers=boot)
        assert made.status_code == 201 and made.json()["created_by"] == "bootstrap"
        assert client.get("/api/demos").status_code == 401
        assert client.get("/api/demos", headers=boot).status_code == 200
        theo = add_account(client, "theo", "teacher")
        assert client.post("/api/demos", json=demo_body(), headers=theo).json()["created_by"] == "theo"
