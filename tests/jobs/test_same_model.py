"""One definition of a training: the same params and seed give bit-identical weights whether the
model is trained by ``teachbench train``, by a train job or as a study's configuration (which
always trains on one thread: the others are asked for one here)."""

import pytest
from typer.testing import CliRunner

from server.cli import app
from server.learning.checkpoint import load_generator, state_fingerprint
from tests.api.conftest import make_client
from tests.api.test_jobs import wait_for

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

PARAMS = {"model": "gru", "arm": "left", "rows": 600, "epochs": 2, "seed": 3, "threads": 1}


def test_the_cli_a_train_job_and_a_study_configuration_make_the_same_model(tmp_path):
    options = ["--model", "gru", "--arm", "left", "--rows", "600", "--epochs", "2", "--seed", "3", "--threads", "1"]
    result = CliRunner().invoke(app, ["train", "--out", str(tmp_path / "cli"), *options])
    assert result.exit_code == 0, result.output
    (path,) = (tmp_path / "cli").iterdir()
    from_cli = state_fingerprint(load_generator(path)[0])

    study = {"methods": ["gru"], "arm": "left", "folds": 1, "seeds": 1, "rows": 600, "epochs": 2, "seed": 3}
    with make_client(tmp_path, workers=1, example=True) as client:
        trained = wait_for(client, client.post("/api/jobs", json={"kind": "train", "params": PARAMS}).json()["id"])
        studied = wait_for(
            client, client.post("/api/jobs", json={"kind": "study", "params": {**study, "off_grid": -1}}).json()["id"]
        )
        assert trained["status"] == studied["status"] == "succeeded", (trained["log"], studied["log"])
        (model_id,) = trained["result"]["model_ids"]
        (model,) = [m for m in client.get("/api/models").json()["data"] if m["id"] == model_id]
        from_job = model["metrics"]["state_sha256"]
    (row,) = studied["result"]["rows"]
    assert (row["method"], row["arm"], row["fold"], row["seed"]) == ("gru", "left", 0, 3)
    assert from_cli == from_job == row["state_sha256"]
