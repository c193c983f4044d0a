"""Requests that race each other lose nothing they acknowledged and answer no 5xx (issue: no
acknowledged sample may be lost). Each race starts its requests together on a barrier; what is
asserted holds whichever request wins."""

from concurrent.futures import ThreadPoolExecutor
from functools import partial
from threading import Barrier

from tests.api.factories import demo_body

ROUNDS = 5


def race(*calls):
    """Run the calls at once (each in its own thread, released together); their answers in order."""
    start = Barrier(len(calls))

    def run(call):
        start.wait()
        return call()

    with ThreadPoolExecutor(len(calls)) as pool:
        return list(pool.map(run, calls))


def demo_id(client) -> int:
    return client.post("/api/demos", json=demo_body()).json()["id"]


def test_concurrent_tag_additions_all_land(client):
    target = demo_id(client)
    answers = race(
        *(lambda i=i: client.post("/api/demos/bulk", json={"ids": [target], "add_tags": [f"t{i}"]}) for i in range(12))
    )
    assert [a.status_code for a in answers] == [200] * 12
    assert sorted(client.get(f"/api/demos/{target}").json()["tags"]) == sorted(f"t{i}" for i in range(12))


def test_label_edits_on_the_same_version_one_wins_the_others_are_told(client):
    target = demo_id(client)
    etag = client.get(f"/api/demos/{target}").headers["etag"]
    answers = race(
        *(
            lambda i=i: client.patch(f"/api/demos/{target}", json={"tags": [f"t{i}"]}, headers={"If-Match": etag})
            for i in range(8)
        )
    )
    codes = [a.status_code for a in answers]
    assert codes.count(200) == 1 and codes.count(412) == 7
    winner = codes.index(200)
    assert "changed since you loaded them" in answers[(winner + 1) % 8].json()["detail"]
    stored = client.get(f"/api/demos/{target}")
    assert stored.json()["tags"] == [f"t{winner}"] and stored.headers["etag"] == answers[winner].headers["etag"]


def test_a_resent_chunk_racing_itself_is_taken_once(client):
    samples = demo_body()["samples"]
    for _ in range(ROUNDS):
        rec = client.post("/api/recordings", json={"arm": "left", "rate_hz": 50}).json()
        chunk = {"seq": 0, "samples": samples[:20]}
        answers = race(*[partial(client.post, f"/api/recordings/{rec['id']}/samples", json=chunk)] * 4)
        assert [a.status_code for a in answers] == [200] * 4
        assert client.get(f"/api/recordings/{rec['id']}").json()["samples"] == 20


def test_finish_racing_an_append_keeps_every_acknowledged_chunk(client):
    samples = demo_body()["samples"]
    for _ in range(ROUNDS):
        rec = client.post("/api/recordings", json={"arm": "left", "rate_hz": 50}).json()
        client.post(f"/api/recordings/{rec['id']}/samples", json={"seq": 0, "samples": samples[:25]})
        append, finish = race(
            partial(client.post, f"/api/recordings/{rec['id']}/samples", json={"seq": 1, "samples": samples[25:]}),
            partial(client.post, f"/api/recordings/{rec['id']}/finish"),
        )
        assert finish.status_code == 201 and append.status_code in (200, 409)
        kept = client.get(f"/api/demos/{finish.json()['id']}").json()["sample_count"]
        assert kept == (50 if append.status_code == 200 else 25)


def test_a_bulk_change_racing_a_delete_answers_found_or_not_found(client):
    for _ in range(ROUNDS):
        kept, doomed = demo_id(client), demo_id(client)
        bulk, deleted = race(
            partial(client.post, "/api/demos/bulk", json={"ids": [kept, doomed], "add_tags": ["x"]}),
            partial(client.delete, f"/api/demos/{doomed}"),
        )
        assert deleted.status_code == 204 and bulk.status_code in (200, 404)
        assert client.get(f"/api/demos/{kept}").json()["tags"] == (["x"] if bulk.status_code == 200 else [])
