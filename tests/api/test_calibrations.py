import pytest

from tests.api.conftest import make_client
from tests.api.test_jobs import wait_for

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains


def test_a_calibration_needs_targets_and_says_so(client):
    refused = client.post("/api/jobs", json={"kind": "calibrate", "params": {}})
    assert refused.status_code == 422 and "at least 4 targets" in refused.json()["detail"]
    assert client.get("/api/calibrations").json() == {"data": [], "count": 0}
    assert client.get("/api/calibrations/7").status_code == 404


def test_calibrate_job_stores_a_calibration_that_training_then_plans_with(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        job = wait_for(
            client,
            client.post("/api/jobs", json={"kind": "calibrate", "params": {"leave_one_out": False}}).json()["id"],
        )
        assert job["status"] == "succeeded", job["message"]
        (calibration_id,) = job["result"]["calibration_ids"]
        page = client.get("/api/calibrations").json()
        assert page["count"] == 1 and page["data"][0]["id"] == calibration_id and page["data"][0]["in_use"]
        calibration = client.get(f"/api/calibrations/{calibration_id}").json()
        assert calibration["job_id"] == job["id"] and len(calibration["target_ids"]) == 24
        summary = calibration["summary"]
        # The bundled example data was taught on a URDF-exact robot: nothing much to correct.
        assert max(abs(v) for v in calibration["deviations"].values()) < 0.005
        for arm in ("left", "right"):
            assert summary["arms"][arm]["after"]["median_mm"] < 1.0
        assert {p["name"] for p in summary["parameters"] if not p["fitted"]} == set(summary["held"])

        train = {"model": "mdc", "arm": "left", "rows": 200, "synthesise": 0.0, "refine": False}
        urdf = {**train, "robot_model": "urdf"}
        for params, expected in ((train, calibration_id), (urdf, None)):
            trained = wait_for(client, client.post("/api/jobs", json={"kind": "train", "params": params}).json()["id"])
            assert trained["status"] == "succeeded", trained["message"]
            (model_id,) = trained["result"]["model_ids"]
            assert client.get(f"/api/models/{model_id}").json()["metrics"]["calibration_id"] == expected


QUICK = {"model": "mdc", "arm": "left", "rows": 200, "synthesise": 0.0, "refine": False}


def _train(client, **params) -> dict:
    job = wait_for(client, client.post("/api/jobs", json={"kind": "train", "params": {**QUICK, **params}}).json()["id"])
    assert job["status"] == "succeeded", job["message"]
    return job


def _model(client, job: dict) -> dict:
    (model_id,) = job["result"]["model_ids"]
    return client.get(f"/api/models/{model_id}").json()


def test_training_calibrates_first_when_the_targets_changed_and_reuses_a_current_calibration(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        first = _train(client)
        (made,) = first["result"]["calibration_ids"]
        assert client.get(f"/api/calibrations/{made}").json()["job_id"] == first["id"]
        model = _model(client, first)
        assert model["metrics"]["calibration_id"] == made and model["serving"]
        assert model["planned_with"].startswith(f"calibration {made} from 24 targets (there was none; hand to mark")

        again = _train(client)
        assert again["result"]["calibration_ids"] == []
        assert _model(client, again)["planned_with"] == f"calibration {made} (24 targets)"

        target = client.get("/api/targets").json()["data"][0]
        client.delete(f"/api/targets/{target['id']}/observations/{target['observations'][0]['id']}").raise_for_status()
        changed = _train(client)
        (refitted,) = changed["result"]["calibration_ids"]
        assert refitted != made
        assert f"the targets changed since calibration {made}" in _model(client, changed)["planned_with"]
        assert client.get("/api/calibrations").json()["count"] == 2


def test_a_model_planned_with_the_urdf_serves_only_when_accepted_with_a_reason(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        calibrated = _model(client, _train(client))
        urdf = _model(client, _train(client, robot_model="urdf"))
        assert urdf["planned_with"] == "the URDF (robot_model urdf)" and not urdf["serving"]
        assert "plans with the URDF while calibration" in urdf["metrics"]["held_back"]
        assert client.get(f"/api/models/{calibrated['id']}").json()["serving"]

        silent = client.patch(f"/api/models/{urdf['id']}", json={"decision": "accepted", "decision_note": " "})
        assert silent.status_code == 422 and "decision_note" in silent.json()["detail"]
        assert not client.get(f"/api/models/{urdf['id']}").json()["serving"]
        chosen = client.patch(
            f"/api/models/{urdf['id']}", json={"decision": "accepted", "decision_note": "the URDF for a baseline"}
        )
        assert chosen.status_code == 200 and chosen.json()["serving"]
        (left,) = [s for s in client.get("/api/serving").json()["data"] if s["role"] == "left"]
        assert left["model_id"] == urdf["id"] and "the URDF for a baseline" in left["reason"]


def test_without_enough_targets_to_calibrate_training_plans_with_the_urdf_and_says_why(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        for arm in ("left", "right"):
            for target in client.get("/api/targets", params={"arm": arm}).json()["data"][3:]:
                client.delete(f"/api/targets/{target['id']}").raise_for_status()
        job = _train(client)
        assert job["result"]["calibration_ids"] == []
        model = _model(client, job)
        assert model["metrics"]["calibration_id"] is None and model["serving"]
        assert model["planned_with"].startswith("the URDF: calibration impossible (left arm: 3 targets")
        assert "it needs at least 4 targets with observations on an arm" in job["result"]["robot_model"]
