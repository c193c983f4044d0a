"""The sequential A/B as a job: two real generators of one arm on the same simulated trials until
they are separated or the budget is spent."""

import pytest

from server.robot.workbench import arm_for_side
from tests.api.conftest import make_client
from tests.api.test_jobs import wait_for

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

QUICK = {"rows": 300, "epochs": 1, "arm": "left"}


def trained(client, params: dict) -> list[int]:
    job = wait_for(client, client.post("/api/jobs", json={"kind": "train", "params": params}).json()["id"])
    assert job["status"] == "succeeded", job["log"]
    return job["result"]["model_ids"]


def test_a_sequential_job_runs_paired_trials_on_the_compared_arm_and_states_its_rule(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        trained(client, {"model": "svm"})
        (mdc,) = trained(client, {**QUICK, "model": "mdc"})
        (gmr,) = trained(client, {**QUICK, "model": "gmr"})
        params = {"first": [mdc], "second": [gmr], "batch": 3, "budget": 6, "seed": 4}
        job = wait_for(client, client.post("/api/jobs", json={"kind": "sequential", "params": params}).json()["id"])
        assert job["status"] == "succeeded", job["log"]
        result = job["result"]
        assert result["first_ids"] == [mdc] and result["second_ids"] == [gmr]
        assert result["plan"] == {"batch": 3, "budget": 6, "alpha": 0.05, "alpha_per_look": 0.025}
        looks = result["looks"]
        assert [look["trials"] for look in looks] in ([3], [3, 6])  # stopped at a look, or at the budget
        assert result["separated"] == (looks[-1]["p"] <= 0.025)
        assert all(arm_for_side(t["cube_xy"][1]) == "left" for t in result["trials"])  # the arm both have
        last = looks[-1]
        assert (last["first_successes"], last["second_successes"]) == (
            sum(t["first"] for t in result["trials"]),
            sum(t["second"] for t in result["trials"]),
        )
        assert sum("p = " in line for line in job["log"]) == len(looks)  # a progress line per look


def test_a_sequential_job_names_what_it_cannot_compare(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        trained(client, {"model": "svm"})
        (left,) = trained(client, {**QUICK, "model": "mdc"})
        (right,) = trained(client, {**QUICK, "model": "mdc", "arm": "right"})
        bad = client.post("/api/jobs", json={"kind": "sequential", "params": {"first": [left], "second": []}})
        assert bad.status_code == 422 and "params.second" in bad.json()["detail"]
        tight = {"first": [left], "second": [right], "batch": 10, "budget": 5}
        refused = client.post("/api/jobs", json={"kind": "sequential", "params": tight})
        assert refused.status_code == 422 and "params.budget" in refused.json()["detail"]
        apart = {"first": [left], "second": [right]}
        job = wait_for(client, client.post("/api/jobs", json={"kind": "sequential", "params": apart}).json()["id"])
        assert job["status"] == "failed" and "no arm in common" in job["message"]
