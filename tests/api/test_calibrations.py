from tests.api.conftest import make_client
from tests.api.test_jobs import wait_for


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
