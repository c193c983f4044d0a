"""A study job through the API: many configurations, progress per configuration, the results table."""

from server.robot.workbench import PLACEMENTS, arm_for_side
from tests.api.conftest import make_client
from tests.api.test_jobs import wait_for, wait_running

SMALL = {"methods": ["gru", "mdc"], "arm": "left", "folds": 1, "seeds": 1, "rows": 300, "epochs": 1}


def test_a_study_job_runs_every_configuration_and_tables_them(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        job = wait_for(client, client.post("/api/jobs", json={"kind": "study", "params": SMALL}).json()["id"])
        assert job["status"] == "succeeded", job["log"]
        result = job["result"]
        assert (result["configurations"], result["succeeded"], result["failed"]) == (2, 2, 0)
        assert result["executor"] == "here, one after another"
        # Each configuration's own closed loop on its arm's grid placements (one selector for all).
        left_grid = sum(arm_for_side(y) == "left" for _, y in PLACEMENTS)
        assert [r["loop_on_grid"][1] for r in result["rows"]] == [left_grid, left_grid]
        assert all(0 <= r["loop_on_grid"][0] <= left_grid for r in result["rows"])
        assert [(r["method"], r["arm"], r["fold"], r["seed"]) for r in result["rows"]] == [
            ("gru", "left", 0, 0),
            ("mdc", "left", 0, 0),
        ]
        assert result["table"][0].startswith("left arm (1 folds × seeds")
        assert [line.split()[0] for line in result["table"][2:]] == ["gru", "mdc"]
        assert sum("/2 " in line and "held-out median" in line for line in job["log"]) == 2  # one per configuration


def test_study_params_are_checked_and_a_cancel_stops_it(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        bad = client.post("/api/jobs", json={"kind": "study", "params": {"methods": ["gru", "transformer"]}})
        assert bad.status_code == 422 and "params.methods" in bad.json()["detail"]
        too_many = client.post("/api/jobs", json={"kind": "study", "params": {**SMALL, "folds": 60}})
        assert too_many.status_code == 422 and "held-out folds (0–9), not 60 folds" in too_many.json()["detail"]
        long = {**SMALL, "methods": ["gru"], "epochs": 60, "patience": 60, "rows": 30_000, "seeds": 8}
        job = client.post("/api/jobs", json={"kind": "study", "params": long}).json()
        wait_running(client, job["id"])
        client.post(f"/api/jobs/{job['id']}/cancel")
        assert wait_for(client, job["id"])["status"] == "cancelled"
