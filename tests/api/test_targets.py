import re

import numpy as np

from server.robot.kinematics import arm_fk, rest_posture
from tests.api.conftest import make_client


def test_targets_with_numeric_and_image_observations(client):
    target = client.post(
        "/api/targets",
        json={
            "arm": "left",
            "joints": rest_posture("left").tolist(),
            "observations": [{"cx": 0.5, "cy": 0.4, "head_pitch": 0.1, "head_yaw": 0.2}],
        },
    ).json()
    assert len(target["observations"]) == 1
    assert target["joint_names"][0] == "LShoulderPitch" and target["cube_xy"] is None
    np.testing.assert_allclose(target["grasp_point"], arm_fk("left", rest_posture("left")[None])[0][0], atol=1e-4)
    image = client.get(
        "/api/robot/camera.png", params={"head_pitch": 0.137, "head_yaw": 0.397, "placement": 20}
    ).content
    obs = client.post(
        f"/api/targets/{target['id']}/observations",
        data={"head_pitch": 0.137, "head_yaw": 0.397},
        files={"image": ("cam.png", image, "image/png")},
    ).json()
    assert obs["detected"] and abs(obs["cx"] - 0.5003) < 0.01
    assert client.get(f"/api/targets/{target['id']}/observations/{obs['id']}/image").content == image
    blank = client.get("/api/robot/camera.png", params={"head_pitch": 0.3, "head_yaw": 0.0}).content
    refused = client.post(
        f"/api/targets/{target['id']}/observations",
        data={"head_pitch": 0, "head_yaw": 0},
        files={"image": ("b.png", blank, "image/png")},
    )
    assert refused.status_code == 422 and "no mark" in refused.json()["detail"]
    assert len(client.get(f"/api/targets/{target['id']}").json()["observations"]) == 2


def test_bad_targets_are_named(client):
    assert client.post("/api/targets", json={"arm": "left", "joints": [0, 0, 0, 0]}).status_code == 422
    bad_obs = {
        "arm": "left",
        "joints": rest_posture("left").tolist(),
        "observations": [{"cx": 1.5, "cy": 0.4, "head_pitch": 0, "head_yaw": 0}],
    }
    response = client.post("/api/targets", json=bad_obs)
    assert response.status_code == 422 and "cx" in str(response.json()["detail"])
    assert client.get("/api/targets").json()["count"] == 0
    assert (
        client.post(
            "/api/targets/5/observations", data={"head_pitch": 0, "head_yaw": 0, "cx": 0.5, "cy": 0.5}
        ).status_code
        == 404
    )


def test_the_demos_of_a_grasp_are_those_ending_nearest_its_posture(tmp_path):
    from tests.api.conftest import make_client

    with make_client(tmp_path, workers=0, example=True) as client:
        targets = client.get("/api/targets", params={"limit": 500}).json()["data"]
        left = [t for t in targets if t["arm"] == "left"]
        mine = client.get(f"/api/targets/{left[0]['id']}/demos").json()
        assert mine["count"] == 4  # the example data: 4 demos per grasp
        joints = np.array([t["joints"] for t in left])
        for demo in mine["data"]:
            final = np.array(client.get(f"/api/demos/{demo['id']}").json()["samples"][-1])
            assert np.argmin(np.linalg.norm(joints - final, axis=1)) == 0
        assert client.get("/api/targets/99999/demos").status_code == 404


def test_a_sighting_that_disagrees_with_the_targets_others_is_flagged(tmp_path):
    """A photo taken after the cube moved 5 cm sees the mark elsewhere on the bench: kept (it may be
    right), but flagged with how far off it is; the target's own sightings agree to a millimetre."""
    with make_client(tmp_path, workers=0, example=True) as client:
        target = client.get("/api/targets").json()["data"][7]
        assert all(o["offset_mm"] < 1 and o["warning"] is None for o in target["observations"])
        seen = target["observations"][0]
        moved = {**{k: seen[k] for k in ("head_pitch", "head_yaw")}, "cx": seen["cx"] + 0.05, "cy": seen["cy"] - 0.1}
        added = client.post(f"/api/targets/{target['id']}/observations", data=moved).json()
        assert added["offset_mm"] > 20 and "other sightings" in added["warning"]
        again = client.get(f"/api/targets/{target['id']}").json()["observations"]
        assert [o["warning"] is not None for o in again] == [False] * 5 + [True]  # the median is not fooled


def test_a_second_target_at_a_taught_grasp_asks_first_and_demos_never_change_target_unasked(tmp_path):
    """Capturing again where a grasp is taught would make a second target that silently takes that
    grasp's demos (their template and odd-demo scores change): refused with both named, stored
    only when asked for."""
    with make_client(tmp_path, workers=0, example=True) as client:
        taught = client.get("/api/targets", params={"arm": "left"}).json()["data"][3]
        own = [d["id"] for d in client.get(f"/api/targets/{taught['id']}/demos").json()["data"]]
        count = client.get("/api/targets").json()["count"]
        ends = [client.get(f"/api/demos/{i}").json()["samples"][-1] for i in own]
        again = {"arm": "left", "joints": np.mean(ends, axis=0).tolist()}  # where the hand was, as a capture is
        refused = client.post("/api/targets", json=again)
        detail = refused.json()["detail"]
        assert refused.status_code == 409 and refused.json()["code"] == "duplicate_target"
        assert f"target {taught['id']} of the left arm already grasps here" in detail
        taken = re.search(rf"it would take demos ([\d, ]+) from target {taught['id']}\b", detail)
        assert taken and set(map(int, taken.group(1).split(", "))) <= set(own)
        assert client.get("/api/targets").json()["count"] == count
        assert [d["id"] for d in client.get(f"/api/targets/{taught['id']}/demos").json()["data"]] == own
        made = client.post("/api/targets", params={"allow_duplicate": True}, json=again)
        assert made.status_code == 201 and client.get("/api/targets").json()["count"] == count + 1
        elsewhere = {"arm": "left", "joints": rest_posture("left").tolist()}  # no demo ends at rest
        assert client.post("/api/targets", json=elsewhere).status_code == 201
