"""The rules at the boundary (issue: every 500 is a bug): one text rule and one number rule for
every field, booleans are not numbers, refusals echo no input JSON cannot carry and no server
path, HEAD answers where GET does, wrong tokens back off per client address."""

import json

import pytest

from server.api.guard import client_address
from tests.api.conftest import make_client
from tests.api.factories import demo_body


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("POST", "/api/demos", demo_body(notes="a\ud800b")),
        ("POST", "/api/demos", demo_body(task="nul\x00task")),
        ("POST", "/api/demos", demo_body(tags=["\u202etxt.exe"])),
        ("POST", "/api/recordings", {"arm": "left", "task": "\u2066isolate"}),
        ("POST", "/api/targets", {"arm": "left", "joints": [0.0] * 5, "notes": "bom\ufeff"}),
    ],
)
def test_text_the_database_cannot_encode_or_that_hides_what_it_says_is_a_422_naming_the_field(
    client, method, path, body
):
    text = json.dumps(body)  # ensure_ascii: a lone surrogate is the escape "\ud800", as a client may send it
    response = client.request(method, path, content=text, headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    [error] = response.json()["detail"]
    assert error["type"] == "value_refused" and "U+" in error["msg"] and len(error["loc"]) >= 2
    assert "input" not in error  # never the raw value back
    assert client.get("/api/demos").json()["count"] == 0 and client.get("/api/targets").json()["count"] == 0


def test_a_nul_in_a_query_is_refused_before_any_database_reads_it(client):
    response = client.get("/api/demos", params={"task": "a\x00b"})
    assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["query", "task"]


@pytest.mark.parametrize(
    ("path", "body", "field"),
    [
        ("/api/demos", {**demo_body(), "rate_hz": True}, "rate_hz"),
        ("/api/view/cube", {"x": 0.2, "y": False}, "y"),
        ("/api/link", {"url": "tcp://127.0.0.1:9559", "insecure": 0}, "insecure"),
        ("/api/demos", {**demo_body(), "task": 7}, "task"),
        ("/api/recordings/1/samples", {"seq": 2**40, "samples": [[0.0] * 5]}, "seq"),
    ],
)
def test_booleans_are_not_numbers_numbers_not_booleans_and_integers_fit_the_columns(tmp_path, path, body, field):
    with make_client(tmp_path, workers=0, view=False) as client:
        client.post("/api/recordings", json={"arm": "left"})
        response = client.post(path, json=body)
        assert response.status_code == 422 and field in str(response.json()["detail"]), response.text


def test_an_unknown_field_is_refused_not_dropped(client):
    response = client.post("/api/demos", json={**demo_body(), "nots": "misspelt"})
    assert response.status_code == 422 and "nots" in str(response.json()["detail"])


def test_a_nan_literal_a_key_twice_and_a_deep_nesting_are_refused_cleanly(client):
    for text in ('{"arm": "left", "rate_hz": NaN, "samples": []}', '{"arm": "left", "arm": "right"}', "[" * 5000):
        response = client.post("/api/demos", content=text, headers={"content-type": "application/json"})
        assert response.status_code == 422 and response.json()["code"] == "value_refused", response.text


def test_head_answers_where_get_does_with_the_gets_headers_and_no_body(client):
    demo = client.post("/api/demos", json=demo_body()).json()
    for path in ("/api/facts", f"/api/demos/{demo['id']}", "/api/health"):
        got, head = client.get(path), client.head(path)
        assert head.status_code == got.status_code == 200 and head.content == b""
        assert head.headers["content-length"] == got.headers["content-length"]
    assert client.head("/api/demos/999").status_code == 404
    assert client.head("/api/demos/bulk-delete").status_code == 405


def test_wrong_tokens_back_off_per_address_and_the_right_one_resets_it(tmp_path):
    with make_client(tmp_path, workers=0, token="s3cret") as client:
        wrong = {"Authorization": "Bearer guess"}
        right = {"Authorization": "Bearer s3cret"}
        assert all(client.post("/api/demos", json=demo_body(), headers=wrong).status_code == 401 for _ in range(10))
        assert client.post("/api/demos", json=demo_body(), headers=right).status_code == 201  # within the free ones
        assert all(client.post("/api/demos", json=demo_body(), headers=wrong).status_code == 401 for _ in range(11))
        held = client.post("/api/demos", json=demo_body(), headers=right)
        # After 11 wrong ones the address waits before any token it sends is looked at.
        assert held.status_code == 429 and int(held.headers["retry-after"]) >= 1
        assert "too many wrong tokens" in held.json()["detail"]
        wrong_tokens = client.app.state.wrong_tokens
        assert wrong_tokens.wait_s("192.0.2.7") == 0.0  # another address is not held
        assert wrong_tokens.wait_s(client_address({"client": ("testclient", 1)})) > 0
        assert client.get("/api/demos").json()["count"] == 1  # nothing refused was stored
