"""A lab of people in a real browser (issue: accounts and roles, every change attributed, every
model's data exact): signing in and out, what a teacher may not do and a reviewer may, and the
Models page's sentence on what a model learned from, with its diff after a relabel."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from server.core.roles import Principal, Role
from server.domain import accounts
from tests.api.test_jobs import wait_for
from tests.e2e.browser import browser_page
from tests.live import LiveServer
from tests.waits import http

PASSWORD = "correct horse battery"


@pytest.fixture
def lab(tmp_path):
    """A server with the example data and a lab's accounts; yields its URL and an admin's token headers."""
    server = LiveServer(tmp_path, example=True, workers=1, view=False).start()
    tokens = {}
    with server.app.state.sessions() as session:
        for name, role in (("ada", Role.admin), ("theo", Role.teacher), ("rita", Role.reviewer)):
            account = accounts.create_account(session, name, PASSWORD, role, "test")
            tokens[name] = accounts.create_token(session, Principal(name, role, "token", account.id), "test").secret
        session.commit()
    yield server.url, {name: {"Authorization": f"Bearer {secret}"} for name, secret in tokens.items()}
    server.stop()


def sign_in(page, base: str, name: str) -> None:
    page.goto(f"{base}/#/demos")
    page.fill("#signin-form [name=name]", name)
    page.fill("#signin-form [name=password]", PASSWORD)
    page.click("#signin-form button")
    expect(page.locator("#user-name")).to_contain_text(name)


def test_sign_in_and_out_and_a_teacher_cannot_accept_a_demo_while_a_reviewer_can(lab):
    base, token = lab
    with browser_page() as page:
        page.goto(f"{base}/#/demos")
        expect(page.locator("#signin-form")).to_be_visible()  # nothing of the lab before signing in
        page.fill("#signin-form [name=name]", "theo")
        page.fill("#signin-form [name=password]", "not the password")
        page.click("#signin-form button")
        expect(page.locator("#signin-form .msg")).to_contain_text("wrong name or password")
        sign_in(page, base, "theo")
        expect(page.locator("#user-name")).to_have_text("theo · teacher")
        page.goto(f"{base}/#/demos?demo=1")
        expect(page.locator("#detail h2")).to_contain_text("Demo 1")
        page.select_option("#labels [name=status]", "accepted")
        page.click("#labels button[type=submit]")
        expect(page.locator("#save-msg")).to_contain_text("reviewer")
        assert http.get(f"{base}/api/demos/1", headers=token["ada"]).json()["status"] == "new"
        page.click("#sign-out")
        expect(page.locator("#signin-form")).to_be_visible()
        assert http.get(f"{base}/api/demos/1").status_code == 401  # signed out: nothing without a session

        sign_in(page, base, "rita")
        page.goto(f"{base}/#/demos?demo=1")
        expect(page.locator("#detail h2")).to_contain_text("Demo 1")
        page.select_option("#labels [name=status]", "accepted")
        page.click("#labels button[type=submit]")
        expect(page.locator('#demos tr[data-id="1"] .status')).to_have_text("accepted")
    history = http.get(f"{base}/api/demos/1/history", headers=token["ada"]).json()["data"]
    assert history[0]["by"] == "rita" and history[0]["changes"]["status"] == ["new", "accepted"]


def test_a_teacher_cannot_decide_a_model_and_the_models_page_says_what_it_learned_from(lab):
    base, token = lab
    params = {"model": "mdc", "arm": "left", "rows": 600, "robot_model": "urdf"}
    job = http.post(f"{base}/api/jobs", json={"kind": "train", "params": params}, headers=token["rita"]).json()
    done = wait_for_job(base, job["id"], token["rita"])
    [model_id] = done["result"]["model_ids"]
    with browser_page() as page:
        sign_in(page, base, "theo")
        page.goto(f"{base}/#/models/{model_id}")
        sentence = page.locator(".snapshot-sentence")
        expect(sentence).to_contain_text("demos of the left arm · snapshot")
        expect(sentence).to_contain_text("nothing changed since")
        expect(page.locator(".decide .accept")).to_be_disabled()  # a teacher does not decide models
        refused = http.patch(f"{base}/api/models/{model_id}", json={"decision": "accepted"}, headers=token["theo"])
        assert refused.status_code == 403
        page.click("#sign-out")
        expect(page.locator("#signin-form")).to_be_visible()  # signed out before anyone signs in again

        left = http.get(f"{base}/api/demos", params={"arm": "left", "limit": 2}, headers=token["ada"]).json()["data"]
        for demo in left:
            http.patch(f"{base}/api/demos/{demo['id']}", json={"status": "rejected"}, headers=token["rita"])
        sign_in(page, base, "rita")
        page.goto(f"{base}/#/models/{model_id}")
        expect(page.locator(".snapshot-sentence")).to_contain_text("2 demos changed since")
        page.click(".snapshot-diff summary")
        expect(page.locator(".snapshot-diff")).to_contain_text(f'demo {left[0]["id"]}: status: "new" → "rejected"')
        page.click(".decide .accept")
        expect(page.locator(".decide .verdict")).to_contain_text("accepted")
    decided = http.get(f"{base}/api/models/{model_id}", headers=token["ada"]).json()
    assert decided["decided_by"] == "rita" and decided["created_by"] == "rita"


def wait_for_job(base: str, job_id: int, headers: dict) -> dict:
    class Client:  # what tests.api.test_jobs.wait_for asks of a client, over HTTP with a token
        @staticmethod
        def get(path: str):
            return http.get(f"{base}{path}", headers=headers)

    done = wait_for(Client, job_id)
    assert done["status"] == "succeeded", done["log"]
    return done
