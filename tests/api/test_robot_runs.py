"""What a robot sends: a target captured on it (its posture, head angles, the mouth camera's
picture) and a real-robot trial; both refused, with nothing stored, when they do not hold."""

import json

import numpy as np
import pytest

from server.robot.vision import encode_png

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

HEAD = (0.137, 0.397)  # the mouth camera sees placement 20's mark from here


@pytest.fixture(scope="module")
def picture_of_p20(scene) -> bytes:
    scene.rest_arms()
    scene.place_cube_at(20)
    return encode_png(scene.render_camera(*HEAD))


@pytest.fixture(scope="module")
def nothing_seen(scene) -> bytes:
    scene.rest_arms()
    scene.place_cube_at(20)
    return encode_png(scene.render_camera(0.4, -1.5))


def capture(client, joints, image: bytes, **params):
    fields = {"arm": "left", "joints": [str(v) for v in joints], "head_pitch": str(HEAD[0]), "head_yaw": str(HEAD[1])}
    return client.post(
        "/api/targets/capture", data=fields, files={"image": ("mouth.png", image, "image/png")}, params=params
    )


def test_a_target_from_the_robot_needs_the_mark_seen_and_the_hand_on_it(
    client, grasp_postures, picture_of_p20, nothing_seen
):
    on_the_cube = grasp_postures["left"][20]
    unseen = capture(client, on_the_cube, nothing_seen)
    assert unseen.status_code == 422 and "does not see the mark" in unseen.json()["detail"]
    away = capture(client, on_the_cube + np.array([0.3, 0.0, 0.0, 0.0, 0.0]), picture_of_p20)
    assert away.status_code == 422 and "mm from the mark the camera sees (at most 30 mm)" in away.json()["detail"]
    assert capture(client, on_the_cube[:4], picture_of_p20).status_code == 422  # four joints
    assert capture(client, on_the_cube, b"not a picture").status_code == 422
    assert client.get("/api/targets").json()["count"] == 0
    made = capture(client, on_the_cube, picture_of_p20)
    assert made.status_code == 201
    target = made.json()
    assert target["notes"] == "captured on the robot" and target["observations"][0]["detected"]
    again = capture(client, on_the_cube, picture_of_p20)
    assert again.status_code == 409 and again.json()["code"] == "duplicate_target"
    assert capture(client, on_the_cube, picture_of_p20, allow_duplicate="true").status_code == 201


def trial(grasp, **changes) -> dict:
    return {
        "arm": "left",
        "trajectory": np.linspace(grasp - 0.2, grasp, 25).tolist(),
        "duration_s": 3.0,
        "safety": {"accepted": True, "reasons": []},
        "outcome": "completed",
        "final_joints": grasp.tolist(),
        "head_pitch": HEAD[0],
        "head_yaw": HEAD[1],
        "robot": "pepper-7 (NAOqi 2.5.10.7)",
        **changes,
    }


def post_trial(client, body: dict, image: bytes | None):
    files = {"image": ("after.png", image, "image/png")} if image is not None else None
    return client.post("/api/robot-runs", data={"run": json.dumps(body)}, files=files)


def test_a_real_robot_trial_keeps_where_the_hand_ended_against_the_mark_seen_after(
    client, grasp_postures, picture_of_p20, nothing_seen
):
    grasp = grasp_postures["left"][20]
    stored = post_trial(client, trial(grasp), picture_of_p20)
    assert stored.status_code == 201
    run = stored.json()
    assert run["outcome"] == "completed" and run["error_mm"] < 2.0 and run["robot"] == "pepper-7 (NAOqi 2.5.10.7)"
    missed = post_trial(client, trial(grasp, outcome="stopped"), nothing_seen).json()
    assert missed["error_mm"] is None and "did not see the mark" in missed["detail"]
    for bad in (
        trial(grasp, outcome="crashed"),
        trial(grasp, final_joints=grasp[:4].tolist()),
        trial(grasp, generator_id=999),
        {**trial(grasp), "colour": "red"},
    ):
        assert post_trial(client, bad, picture_of_p20).status_code == 422
    assert client.post("/api/robot-runs", data={"run": "{not json"}).status_code == 422
    assert [r["outcome"] for r in client.get("/api/robot-runs").json()["data"]] == ["completed", "stopped"]


def test_a_run_s_mark_seen_before_and_after_joins_the_next_calibration(tmp_path, grasp_postures, scene):
    """A run tells the camera's mount (one mark from two head angles), not the arm (its hand need
    not be on the mark): the next calibration fits it beside the taught targets and reports the
    run's hand-to-mark on the fit, and a training after the run calibrates again."""
    from server.robot.vision import detect_mark
    from tests.api.conftest import make_client
    from tests.api.test_calibrations import QUICK
    from tests.api.test_jobs import wait_for

    scene.rest_arms()
    scene.place_cube_at(20)
    before_head = (0.2, 0.3)
    found = detect_mark(scene.render_camera(*before_head))
    after = encode_png(scene.render_camera(*HEAD))
    seen_before = {"cx": found.cx, "cy": found.cy, "head_pitch": before_head[0], "head_yaw": before_head[1]}
    with make_client(tmp_path, workers=1, example=True) as client:
        first = wait_for(client, client.post("/api/jobs", json={"kind": "train", "params": QUICK}).json()["id"])
        assert first["status"] == "succeeded" and len(first["result"]["calibration_ids"]) == 1
        run = post_trial(client, trial(grasp_postures["left"][20], seen_before=seen_before), after).json()
        assert run["seen_before"] == [found.cx, found.cy, *before_head]
        assert run["seen_after"][2:] == list(HEAD) and 0 < run["seen_after"][0] < 1
        assert post_trial(client, trial(grasp_postures["left"][20], seen_before={"cx": 2}), after).status_code == 422

        again = wait_for(client, client.post("/api/jobs", json={"kind": "train", "params": QUICK}).json()["id"])
        (refitted,) = again["result"]["calibration_ids"]  # the run changed what calibration sees
        runs = client.get(f"/api/calibrations/{refitted}").json()["summary"]["runs"]
        assert list(runs) == ["left"] and runs["left"]["ids"] == [run["id"]]
        assert runs["left"]["after_mm"][0] < 3.0  # the grasp posture is on the mark


def test_a_correction_by_hand_is_a_demo_of_the_run_and_its_end_a_new_target(client, grasp_postures, picture_of_p20):
    """The teacher moves the hand from where a run left it onto the mark: the recording names the
    run; the demo is tagged correction and linked both ways, and its end (the hand on the mark the
    run saw) becomes a target; a run is corrected once, by its own arm."""
    grasp = grasp_postures["left"][20]
    seen_before = {"cx": 0.5, "cy": 0.6, "head_pitch": HEAD[0], "head_yaw": HEAD[1]}
    missed = grasp + np.array([0.05, -0.04, 0.0, 0.03, 0.0])  # the run stopped a few cm off
    run = post_trial(client, trial(grasp, final_joints=missed.tolist(), seen_before=seen_before), picture_of_p20)
    run = run.json()
    assert run["error_mm"] > 10 and run["correction_demo_id"] is None
    for refused, code in (({"correcting": 999}, 422), ({"arm": "right", "correcting": run["id"]}, 422)):
        assert client.post("/api/recordings", json={"arm": "left", **refused}).status_code == code
    recording = client.post("/api/recordings", json={"arm": "left", "correcting": run["id"]}).json()
    path = np.linspace(missed, grasp, 40).tolist()
    client.post(f"/api/recordings/{recording['id']}/samples", json={"seq": 0, "samples": path}).raise_for_status()
    demo = client.post(f"/api/recordings/{recording['id']}/finish").json()
    assert "correction" in demo["tags"] and f"corrects robot run {run['id']}" in demo["notes"]
    (stored,) = [r for r in client.get("/api/robot-runs").json()["data"] if r["id"] == run["id"]]
    assert stored["correction_demo_id"] == demo["id"]
    (target,) = client.get("/api/targets").json()["data"]
    assert f"its end is target {target['id']}" in demo["notes"]
    assert target["arm"] == "left" and len(target["observations"]) == 2
    np.testing.assert_allclose(target["joints"], grasp, atol=1e-6)
    again = client.post("/api/recordings", json={"arm": "left", "correcting": run["id"]})
    assert again.status_code == 409 and f"already corrected by demo {demo['id']}" in again.json()["detail"]


def test_predict_sends_the_command_that_lands_where_the_plan_meant_once_runs_show_the_arm_sag(tmp_path):
    """Runs whose arm settled a few mrad off its command teach predict the feed-forward
    correction: the next plan's end moves the other way by about as much, its start stays, and
    the plan says from how many runs."""
    from tests.api.conftest import make_client
    from tests.api.factories import prediction_body
    from tests.api.test_jobs import wait_for

    sag = np.array([0.004, 0.0, 0.0, -0.003, 0.0])
    with make_client(tmp_path, workers=1, example=True) as client:
        for params in ({"model": "svm"}, {"model": "mdc", "arm": "both", "rows": 200, "synthesise": 0.0}):
            job = client.post("/api/jobs", json={"kind": "train", "params": params}).json()
            assert wait_for(client, job["id"])["status"] == "succeeded"
        first = client.post("/api/predict", json=prediction_body()).json()
        assert first["execution_correction"] is None
        sent = np.array(first["trajectory"])
        for _ in range(4):
            run = trial(sent[-1], arm=first["arm"], trajectory=sent.tolist(), final_joints=(sent[-1] + sag).tolist())
            assert post_trial(client, run, None).status_code == 201
        again = client.post("/api/predict", json=prediction_body()).json()
        correction = again["execution_correction"]
        assert correction["runs"] == 4 and correction["joints"][0].endswith("ShoulderPitch")
        np.testing.assert_allclose(correction["correction_mrad"], -1000 * sag, atol=0.5)
        corrected = np.array(again["trajectory"])
        np.testing.assert_allclose(corrected[-1] - sent[-1], -sag, atol=5e-4)
        np.testing.assert_allclose(corrected[0], sent[0], atol=1e-9)


@pytest.mark.parametrize(
    "extra",
    [
        '"events": [{"at_s": 1, "event": "ALMotion/MoveFailed", "value": NaN}]',
        '"events": [{"at_s": 1, "event": "a\\u0000b", "value": 1}]',
        '"events": [{"at_s": 1, "event": "ALMotion/MoveFailed", "value": "\\ud800"}]',
        '"events": [{"at_s": true, "event": "ALMotion/MoveFailed"}]',
        '"events": [{"at_s": 1, "event": "ALMotion/MoveFailed", "value": [[[1]]]}]',
        '"seen_before": {"cx": true, "cy": 0.5, "head_pitch": 0, "head_yaw": 0}',
        '"condition": {"awake": true, "autonomous_life": "solitary", "stiffness": {"LArm": NaN}, '
        '"reflexes": {}, "temperatures": {}, "battery": 50}',
        '"condition": {"awake": true, "autonomous_life": "a\\u202eb", "stiffness": {}, "reflexes": {}, '
        '"temperatures": {}, "battery": 50}',
    ],
)
def test_a_run_s_new_fields_refuse_hostile_values_and_store_nothing(client, grasp_postures, extra):
    body = json.dumps(trial(grasp_postures["left"][20]))[:-1] + ", " + extra + "}"
    assert client.post("/api/robot-runs", data={"run": body}).status_code == 422
    assert client.get("/api/robot-runs").json()["count"] == 0


@pytest.mark.parametrize("correcting", ["true", "1.5", "9223372036854775808", "0"])
def test_a_recording_s_correcting_is_a_run_id_not_a_switch(client, correcting):
    body = '{"arm": "left", "correcting": ' + correcting + "}"
    assert client.post("/api/recordings", content=body, headers={"content-type": "application/json"}).status_code == 422
    assert client.get("/api/recordings").json() == []


def test_the_bridge_keeps_an_event_s_value_as_the_server_takes_it():
    from server.bridge import event_value

    assert event_value(["LArm", "LWristYaw", 3.2, 2.0]) == ["LArm", "LWristYaw", 3.2, 2.0]
    assert event_value([float("nan"), "a\u202eb\x00", {"k": 1}]) == ["nan", "a?b?", "{'k': 1}"]
    assert event_value(list(range(30))) == list(range(20)) and event_value(None) is None
