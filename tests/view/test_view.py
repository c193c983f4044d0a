import time

import numpy as np
import pytest

from server.live import free_port
from server.view.actions import save_recording
from tests.api.conftest import make_client
from tests.api.factories import prediction_body
from tests.api.test_jobs import wait_for


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A server with the example data, a view, and small trained models (module-wide)."""
    port = free_port()
    tmp = tmp_path_factory.mktemp("view")
    with make_client(tmp, workers=1, example=True, view=True, viser_port=port) as client:
        jobs = [
            client.post(
                "/api/jobs", json={"kind": "train", "params": {"rows": 600, "epochs": 1, "input_mode": "bench"}}
            ).json(),
            client.post("/api/jobs", json={"kind": "train", "params": {"model": "svm"}}).json(),
            client.post("/api/jobs", json={"kind": "augment", "params": {"rows": 120, "arm": "left"}}).json(),
        ]
        for job in jobs:
            assert wait_for(client, job["id"])["status"] == "succeeded"
        yield client, port


def test_show_every_kind(trained):
    client, _ = trained
    demo = client.get("/api/demos", params={"arm": "left", "limit": 3}).json()["data"]
    shown = client.post("/api/view/show", json={"what": "demo", "id": demo[0]["id"]}).json()
    assert shown["tracks"][0]["samples"] == demo[0]["sample_count"] and shown["rate_hz"] == 50
    template = client.post("/api/templates", json={"demo_ids": [d["id"] for d in demo]}).json()
    shown = client.post("/api/view/show", json={"what": "template", "id": template["id"]}).json()
    assert len(shown["tracks"]) == 4
    (dataset,) = client.get("/api/datasets").json()
    assert (
        len(
            client.post("/api/view/show", json={"what": "dataset", "id": dataset["id"], "rows": [0, 5]}).json()[
                "tracks"
            ]
        )
        == 2
    )
    gru = client.get("/api/models", params={"kind": "gru", "arm": "right"}).json()["data"][0]
    shown = client.post("/api/view/show", json={"what": "model", "id": gru["id"], "count": 20}).json()
    assert len(shown["tracks"]) == 20
    prediction = prediction_body()
    shown = client.post("/api/view/show", json={"what": "prediction", "prediction": prediction}).json()
    assert shown["tracks"][0]["arm"] == "left"
    assert client.post("/api/view/show", json={"what": "demo", "id": 9999}).status_code == 404
    assert (
        client.post("/api/view/show", json={"what": "dataset", "id": dataset["id"], "rows": [10**6]}).status_code == 422
    )
    regions = client.post("/api/view/regions").json()
    assert regions["visible_points"] > 0 and regions["left"] > 0 and regions["right"] > 0


def test_the_view_replays_at_the_trajectorys_rate(trained):
    client, _ = trained
    view = client.app.state.view
    demo = client.get("/api/demos", params={"limit": 1}).json()["data"][0]
    client.post("/api/view/show", json={"what": "demo", "id": demo["id"]})
    view.playback.playing = True
    time.sleep(1.0)
    view.playback.playing = False
    assert 35 <= view.playback.index <= 60  # ~1 s at 50 Hz (the loop ticks at 30-50 Hz)


def test_recording_in_the_view_lands_as_a_demo_at_50_hz(trained):
    client, _ = trained
    view = client.app.state.view
    with view.lock:
        view.record_arm, view.recording = "left", []
    start = view.arm_posture("left")
    for step in range(20):
        view.set_arm("left", start + 0.01 * step)
        time.sleep(0.05)
    with view.lock:
        samples, view.recording = np.array(view.recording), None
    assert 40 <= len(samples) <= 60  # ~1 s at 50 Hz
    with client.app.state.sessions() as session:
        demo_id = save_recording(session, "left", samples, 50.0)
    demo = client.get(f"/api/demos/{demo_id}").json()
    assert demo["source"] == "sim" and demo["rate_hz"] == 50 and demo["sample_count"] == len(samples)


def test_the_show_dropdowns_are_fed_from_the_database(trained):
    from server.view.actions import item_labels

    client, _ = trained
    with client.app.state.sessions() as session:
        demos = item_labels(session, "demo")
        models = item_labels(session, "model")
    assert len(demos) >= 96  # the example demos (and any recorded by other tests)
    assert demos[0].startswith("#") and all(" gru " in m for m in models)
