"""A study job through the API: many configurations, progress per configuration, the results table."""

import pytest

from server.robot.workbench import PLACEMENTS, arm_for_side
from tests.api.conftest import make_client
from tests.api.test_jobs import wait_for, wait_running

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

SMALL = {"methods": ["gru", "mdc"], "arm": "left", "folds": 1, "seeds": 1, "rows": 300, "epochs": 1, "off_grid": 4}


def test_a_study_job_runs_every_configuration_and_tables_them(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        job = wait_for(client, client.post("/api/jobs", json={"kind": "study", "params": SMALL}).json()["id"])
        assert job["status"] == "succeeded", job["log"]
        result = job["result"]
        assert (result["configurations"], result["succeeded"], result["failed"]) == (2, 2, 0)
        assert result["executor"] == "here, one after another"
        # Each configuration's own closed loop on its arm's grid placements (one selector for all).
        left_grid = sum(arm_for_side(y) == "left" for _, y in PLACEMENTS)
        for row in result["rows"]:
            assert sum(t["on_grid"] for t in row["loop_trials"]) == left_grid
            assert len(row["between_cases_mm"]) > 0 and len(row["held_out_cases_mm"]) > 0
        # Every figure with its interval, and the methods compared pair by pair on the same trials.
        for summary in result["methods"]:
            grid = summary["closed_loop"]["on_grid"]
            assert grid["trials"] == left_grid and grid["ci"][0] <= grid["rate"] <= grid["ci"][1]
            low, high = summary["between_mm"]["ci"]
            assert low <= summary["between_mm"]["median"] <= high
        (pair,) = result["comparisons"]["left"]["closed_loop"]["pairs"]
        assert (pair["a"], pair["b"], pair["pairs"]) == ("gru", "mdc", len(result["rows"][0]["loop_trials"]))
        assert set(result["comparisons"]["left"]["between_mm"]["groups"]) == {"gru", "mdc"}
        assert [(r["method"], r["arm"], r["fold"], r["seed"]) for r in result["rows"]] == [
            ("gru", "left", 0, 0),
            ("mdc", "left", 0, 0),
        ]
        assert result["table"][0].startswith("left arm: 1 configurations per method (1 held-out folds × 1 seeds")
        assert [line.split()[0] for line in result["table"][2:]] == ["gru", "mdc", "g:"]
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


def test_a_curve_job_teaches_more_targets_at_each_point_and_tables_them(tmp_path):
    curve = {"methods": ["mdc"], "counts": [3, 2], "strategies": ["grid", "random"], "draws": 2}
    params = {**curve, "rows": 300, "epochs": 1, "off_grid": 0}
    with make_client(tmp_path, workers=1, example=True) as client:
        job = wait_for(client, client.post("/api/jobs", json={"kind": "curve", "params": params}).json()["id"])
        assert job["status"] == "succeeded", job["log"]
        result = job["result"]
        done = sorted((p["strategy"], p["draw"], p["count"]) for p in result["points"])
        assert done == [
            ("grid", 0, 2),
            ("grid", 0, 3),
            ("random", 0, 2),
            ("random", 0, 3),
            ("random", 1, 2),
            ("random", 1, 3),
        ]
        for point in result["points"]:
            for arm, scored in point["arms"].items():
                assert len(scored["taught"]) == len(set(scored["taught"])) == point["count"], arm
                assert len(scored["loop"]) == sum(arm_for_side(y) == arm for _, y in PLACEMENTS)
        random_three = result["summaries"]["mdc"]["left"]["table"]["random"]["3"]
        assert random_three["draws"] == 2 and len(random_three["served_mm"]["per_draw"]) == 2
        assert result["table"][0].startswith("mdc, left arm: targets taught per arm")
        assert sum("per arm: left loop" in line for line in job["log"]) == 6  # one line per point
