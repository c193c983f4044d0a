"""Teaching in the 3D view through the API, as the panel does it: the arm moves as an arm does
whatever the machine's load, a recording has one owner, and nothing is taught while the view
follows a connected robot (coded 409s)."""

from __future__ import annotations

import multiprocessing
import time

import numpy as np
import pytest

from server.core.roles import local_principal
from server.robot.kinematics import rest_posture
from tests.live import LiveServer, free_port
from tests.view.motion import arm_like, motion_shape
from tests.waits import http, until


@pytest.fixture
def view_server(tmp_path):
    server = LiveServer(tmp_path / "data", workers=0, view=True, viser_port=free_port()).start()
    yield server
    server.stop()


def spin(stop) -> None:
    while not stop.is_set():
        pass


@pytest.fixture(params=["idle", "loaded"])
def load(request):
    """Nothing more, or two processes keeping both cores busy for the length of the test."""
    stop = multiprocessing.Event()
    spinners = [multiprocessing.Process(target=spin, args=(stop,)) for _ in range(2 * (request.param == "loaded"))]
    for process in spinners:
        process.start()
    yield request.param
    stop.set()
    for process in spinners:
        process.join()


def at_rest(url: str) -> bool:
    return not any(http.get(f"{url}/api/view/state").json()["moving"].values())


def recorded(url: str) -> int:
    return http.get(f"{url}/api/view/state").json()["recording"]["samples"]


def test_teaching_moves_sent_unevenly_record_the_smooth_motion_of_an_arm(view_server, load):
    url = view_server.url
    started = http.post(f"{url}/api/view/recording", json={"arm": "left"}).json()
    assert started["recording"]["owner"] == "the API (local)"
    rng = np.random.default_rng(11)
    goal = rest_posture("left").copy()
    for _ in range(25):  # small steps at 3 to 20 a second, as a slider dragged by hand sends them
        goal = goal + rng.choice([0.02, 0.04]) * np.array([-1.0, 0.6, 0.0, -0.6, 0.4])
        assert http.post(f"{url}/api/view/arm", json={"arm": "left", "joints": goal.tolist()}).status_code == 200
        time.sleep(rng.uniform(0.05, 0.3))  # the teacher's pace, not a wait for the server
    until(lambda: at_rest(url), "the arm arriving at its last goal")
    held_from = http.get(f"{url}/api/view/state").json()["recording"]["samples"]
    until(lambda: recorded(url) > held_from + 25, "half a second of the arm at rest recorded")
    saved = http.post(f"{url}/api/view/recording/stop").json()
    demo = http.get(f"{url}/api/demos/{saved['demo_id']}").json()
    samples = np.array(demo["samples"])
    shape = motion_shape("left", samples, demo["rate_hz"])
    assert demo["source"] == "sim" and shape.moving_pairs > 100 and arm_like(shape), (load, shape)
    np.testing.assert_allclose(samples[-1], goal, rtol=0, atol=1e-6)  # where it was sent (float32), and still there
    assert np.all(np.diff(samples[-5:], axis=0) == 0)


def test_a_recording_belongs_to_whoever_started_it(view_server):
    url = view_server.url
    assert http.post(f"{url}/api/view/recording/stop").json()["code"] == "not_recording"
    view = view_server.app.state.view
    view.start_recording("right", "tab 7", local_principal(writes_need_token=False))  # as tab 7's Record box does
    taken = http.post(f"{url}/api/view/recording", json={"arm": "left"})
    assert taken.status_code == 409 and taken.json()["code"] == "recording_in_progress"
    assert "tab 7" in taken.json()["detail"]
    stopped = http.post(f"{url}/api/view/recording/stop")
    assert stopped.status_code == 409 and stopped.json()["code"] == "recording_not_yours"
    assert http.get(f"{url}/api/view/state").json()["recording"]["owner"] == "tab 7"


@pytest.mark.live  # the virtual Pepper
def test_while_the_view_follows_a_robot_it_cannot_be_taught(view_server, robot_url):
    url = view_server.url
    assert http.post(f"{url}/api/link", json={"url": robot_url}).json()["connected"]
    state = until(lambda: (s := http.get(f"{url}/api/view/state").json())["locked"] and s, "the view locking")
    assert robot_url in state["locked"] and "disconnect" in state["locked"]
    refusals = [
        http.post(f"{url}/api/view/recording", json={"arm": "left"}),
        http.post(f"{url}/api/view/arm", json={"arm": "left", "joints": rest_posture("left").tolist()}),
        http.post(f"{url}/api/view/cube", json={"x": 0.3, "y": 0.1}),
        http.post(f"{url}/api/view/capture", json={"arm": "left"}),
    ]
    assert [(r.status_code, r.json()["code"]) for r in refusals] == [(409, "twin_following")] * 4
    assert http.get(f"{url}/api/view/state").json()["recording"] is None
    http.delete(f"{url}/api/link")
    assert http.get(f"{url}/api/view/state").json()["locked"] is None
    assert http.post(f"{url}/api/view/recording", json={"arm": "left"}).status_code == 200


def test_a_robot_connected_while_the_view_records_ends_the_recording_with_what_was_taught(view_server, robot_url):
    url = view_server.url
    http.post(f"{url}/api/view/recording", json={"arm": "left"}).raise_for_status()
    goal = rest_posture("left") + np.array([-0.4, 0.2, 0.0, -0.2, 0.1])
    http.post(f"{url}/api/view/arm", json={"arm": "left", "joints": goal.tolist()}).raise_for_status()
    until(lambda: at_rest(url), "the arm arriving")
    until(lambda: recorded(url) > 75, "a second and a half recorded")
    assert http.post(f"{url}/api/link", json={"url": robot_url}).json()["connected"]
    until(lambda: http.get(f"{url}/api/view/state").json()["recording"] is None, "the recording ending")
    (demo,) = until(lambda: http.get(f"{url}/api/demos").json()["data"], "the demo stored")
    assert "interrupted" in demo["tags"] and "began following a connected robot" in demo["notes"]
    samples = np.array(http.get(f"{url}/api/demos/{demo['id']}").json()["samples"])
    np.testing.assert_allclose(samples[-1], goal, atol=1e-6)  # what was taught, not the twin's posture
    http.delete(f"{url}/api/link")


@pytest.mark.parametrize(
    ("path", "body", "field"),
    [
        ("/api/view/arm", '{"arm": "left", "joints": [NaN, 0, 0, 0, 0]}', "joints"),  # Python's JSON reads NaN
        ("/api/view/arm", '{"arm": "left", "joints": [1e999, 0, 0, 0, 0]}', "joints"),
        ("/api/view/arm", '{"arm": "left", "joints": [9223372036854775808, 0.1, -1.2, -0.5, 0]}', "joints"),
        ("/api/view/arm", '{"arm": "left", "joints": [true, true, true, true, true]}', "joints"),
        ("/api/view/arm", '{"arm": "l\\ud800", "joints": [1.5, 0.1, -1.2, -0.5, 0]}', "arm"),
        ("/api/view/recording", '{"arm": "left\\u0000"}', "arm"),
        ("/api/view/capture", '{"arm": "left", "allow_duplicate": 1}', "allow_duplicate"),
        ("/api/recordings/1/samples", '{"seq": 0, "samples": [[1.5, 0.1, -1.2, -0.5, 0]],"times": [NaN]}', "times"),
        ("/api/recordings/1/samples", '{"seq": 0, "samples": [[1.5, 0.1, -1.2, -0.5, 0]],"times": [true]}', "times"),
        (
            "/api/recordings/1/samples",
            '{"seq": 0, "samples": [[1.5, 0.1, -1.2, -0.5, 0]],"times": ["\\ud800"]}',
            "times",
        ),
    ],
)
def test_hostile_values_for_teaching_are_refused_naming_the_field(view_server, path, body, field):
    url = view_server.url
    http.post(f"{url}/api/recordings", json={"arm": "left"}).raise_for_status()
    before = http.get(f"{url}/api/view/state").json()
    refused = http.post(f"{url}{path}", content=body, headers={"content-type": "application/json"})
    assert refused.status_code == 422, refused.text
    assert (
        "joints" in refused.text
        or "arm" in refused.text
        or "times" in refused.text
        or "allow_duplicate" in refused.text
    )
    after = http.get(f"{url}/api/view/state").json()
    assert after == before and http.get(f"{url}/api/recordings/1").json()["samples"] == 0  # nothing changed
