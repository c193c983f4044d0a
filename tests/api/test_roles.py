"""Who may change what (issue: a lab of people): every write route of the OpenAPI document against
every role, on SQLite and PostgreSQL. Below its role a request is refused (401 without
credentials, 403 with) and changes nothing; at or above it, the role is never the refusal."""

from __future__ import annotations

import hashlib

import pytest
from sqlalchemy import select

from server.core.roles import Role
from storage.models import ApiToken, Base, LoginSession
from tests.api.conftest import ROLES, add_account
from tests.api.factories import demo_body

# Hundreds to thousands of requests per database: make test-fast leaves it out.
pytestmark = pytest.mark.fuzz

# The lists, route by route: the lowest role that may make the request. A role may do
# everything the one below it may.
ROLE_OF = {
    # reading: a viewer reads everything, and what only reads though it is a POST
    ("POST", "/api/predict"): "viewer",
    ("POST", "/api/robot/detect"): "viewer",
    ("POST", "/api/exports"): "viewer",
    ("POST", "/api/jobs/estimate"): "viewer",
    ("POST", "/api/view/show"): "viewer",
    ("POST", "/api/view/regions"): "viewer",
    ("POST", "/api/view/bench-map"): "viewer",
    ("POST", "/api/link/stop"): "viewer",  # anyone in the room may stop the robot
    ("PUT", "/api/auth/password"): "viewer",
    ("POST", "/api/tokens"): "viewer",
    ("DELETE", "/api/tokens/{token_id}"): "viewer",
    # a teacher records, captures targets, labels and trims their own demos
    ("POST", "/api/demos"): "teacher",
    ("POST", "/api/demos/import"): "teacher",
    ("PATCH", "/api/demos/{demo_id}"): "teacher",
    ("POST", "/api/demos/bulk"): "teacher",
    ("POST", "/api/recordings"): "teacher",
    ("POST", "/api/recordings/{recording_id}/samples"): "teacher",
    ("POST", "/api/recordings/{recording_id}/finish"): "teacher",
    ("POST", "/api/recordings/{recording_id}/discard"): "teacher",
    ("POST", "/api/targets"): "teacher",
    ("POST", "/api/targets/capture"): "teacher",
    ("PATCH", "/api/targets/{target_id}"): "teacher",
    ("POST", "/api/targets/{target_id}/observations"): "teacher",
    ("POST", "/api/robot-runs"): "teacher",
    ("POST", "/api/view/arm"): "teacher",
    ("POST", "/api/view/cube"): "teacher",
    ("POST", "/api/view/recording"): "teacher",
    ("POST", "/api/view/recording/stop"): "teacher",
    ("POST", "/api/view/capture"): "teacher",
    ("POST", "/api/link"): "teacher",
    ("DELETE", "/api/link"): "teacher",
    ("PUT", "/api/link/teaching"): "teacher",
    ("POST", "/api/link/compliance"): "teacher",
    ("POST", "/api/link/recording"): "teacher",
    ("POST", "/api/link/recording/stop"): "teacher",
    ("DELETE", "/api/link/last-demo"): "teacher",
    ("POST", "/api/link/targets"): "teacher",
    ("POST", "/api/link/targets/{target_id}/views"): "teacher",
    ("POST", "/api/link/predict"): "teacher",
    ("POST", "/api/link/run"): "teacher",
    # a reviewer accepts and rejects, decides models, runs jobs
    ("POST", "/api/demos/suspicions"): "reviewer",
    ("POST", "/api/demos/segment-proposals"): "reviewer",
    ("POST", "/api/templates"): "reviewer",
    ("POST", "/api/jobs"): "reviewer",
    ("POST", "/api/jobs/{job_id}/cancel"): "reviewer",
    ("POST", "/api/jobs/{job_id}/retry"): "reviewer",
    ("PATCH", "/api/models/{model_id}"): "reviewer",
    # an admin: accounts, deletes, settings
    ("POST", "/api/accounts"): "admin",
    ("PATCH", "/api/accounts/{account_id}"): "admin",
    ("DELETE", "/api/demos/{demo_id}"): "admin",
    ("POST", "/api/demos/bulk-delete"): "admin",
    ("DELETE", "/api/targets/{target_id}"): "admin",
    ("DELETE", "/api/targets/{target_id}/observations/{observation_id}"): "admin",
    ("DELETE", "/api/jobs/{job_id}"): "admin",
    ("DELETE", "/api/models/{model_id}"): "admin",
    ("PUT", "/api/link/addresses"): "admin",
}
PUBLIC = {("POST", "/api/auth/login"), ("POST", "/api/auth/logout")}  # signing in and out


def write_operations(client) -> dict[tuple[str, str], dict]:
    return {
        (method.upper(), path): operation
        for path, operations in client.app.openapi()["paths"].items()
        for method, operation in operations.items()
        if method != "get"
    }


def digest(client) -> str:
    """Every stored row but the sign-in bookkeeping (a token's last use is written as it is used)."""
    h = hashlib.sha256()
    with client.app.state.sessions() as session:
        for table in Base.metadata.sorted_tables:
            if table.name in (ApiToken.__tablename__, LoginSession.__tablename__):
                continue
            for row in session.execute(select(table)).all():
                h.update(repr(tuple(row)).encode("utf-8", "backslashreplace"))
    return h.hexdigest()


def test_every_write_route_has_its_role_in_the_table_and_in_the_openapi_document(client):
    operations = write_operations(client)
    assert set(operations) == set(ROLE_OF) | PUBLIC  # a new write route must say who may make it
    for key, operation in operations.items():
        assert operation["x-role"] == ("public" if key in PUBLIC else ROLE_OF[key]), key


def test_each_role_may_make_exactly_its_requests_and_a_refused_one_stores_nothing(client, lab):
    client.post("/api/demos", json=demo_body(), headers=lab["teacher"])  # something to refuse changes to
    ids = {"demo_id": 999_999, "recording_id": 999_999, "target_id": 999_999, "observation_id": 999_999}
    ids |= {"job_id": 999_999, "model_id": 999_999, "account_id": 999_999, "token_id": 999_999}
    callers = {"nobody": {}, **{role: lab[role] for role in ROLES}}
    for (method, path), needed in ROLE_OF.items():
        url = path.format(**ids)
        for caller, headers in callers.items():
            before = digest(client)
            answer = client.request(method, url, json={}, headers=headers)
            allowed = caller != "nobody" and Role[caller] >= Role[needed]
            where = f"{method} {path} as {caller}"
            if allowed:
                assert answer.status_code not in (401, 403), f"{where}: {answer.text}"
                continue
            assert answer.status_code == (401 if caller == "nobody" else 403), f"{where}: {answer.text}"
            assert answer.json()["code"] == ("unauthenticated" if caller == "nobody" else "forbidden"), where
            assert digest(client) == before, f"{where} changed what is stored"


def test_a_teacher_labels_and_trims_only_their_own_demos_and_never_accepts_one(client, lab):
    mine = client.post("/api/demos", json=demo_body(), headers=lab["teacher"]).json()
    other = add_account(client, "tess", "teacher")
    theirs = client.post("/api/demos", json=demo_body(samples=90), headers=other).json()
    assert mine["created_by"] == "theo" and theirs["created_by"] == "tess"
    edit = {"tags": ["wobbly"], "trim": [0.1, 0.5], "notes": "a slow one"}
    assert client.patch(f"/api/demos/{mine['id']}", json=edit, headers=lab["teacher"]).status_code == 200
    refused = client.patch(f"/api/demos/{theirs['id']}", json=edit, headers=lab["teacher"])
    assert refused.status_code == 403 and "tess" in refused.json()["detail"]
    accept = client.patch(f"/api/demos/{mine['id']}", json={"status": "accepted"}, headers=lab["teacher"])
    assert accept.status_code == 403 and "reviewer" in accept.json()["detail"]
    bulk = {"ids": [mine["id"]], "status": "accepted"}
    assert client.post("/api/demos/bulk", json=bulk, headers=lab["teacher"]).status_code == 403
    assert client.get(f"/api/demos/{mine['id']}", headers=lab["viewer"]).json()["status"] == "new"
    assert client.patch(f"/api/demos/{theirs['id']}", json={"status": "accepted"}, headers=lab["reviewer"]).is_success
    mine_only = client.get("/api/demos", params={"recorded_by": "theo"}, headers=lab["viewer"]).json()
    assert [d["id"] for d in mine_only["data"]] == [mine["id"]]


def test_a_teacher_adds_to_only_the_recordings_and_targets_they_started(client, lab):
    recording = client.post("/api/recordings", json={"arm": "left"}, headers=lab["teacher"]).json()
    other = add_account(client, "tess", "teacher")
    chunk = {"seq": 0, "samples": demo_body(samples=60)["samples"]}
    path = f"/api/recordings/{recording['id']}"
    assert client.post(f"{path}/samples", json=chunk, headers=other).status_code == 403
    assert client.post(f"{path}/discard", headers=other).status_code == 403
    assert client.post(f"{path}/samples", json=chunk, headers=lab["teacher"]).status_code == 200
    demo = client.post(f"{path}/finish", headers=lab["teacher"]).json()
    assert demo["created_by"] == "theo"
