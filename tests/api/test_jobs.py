import io
import json
import math
import time

import pytest
from mcap.reader import make_reader

from server.api.schemas import PredictResponse
from server.exchange.files import read_demo_file
from tests.api.conftest import make_client
from tests.api.factories import prediction_body
from tests.waits import HANG_S

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains


def wait_for(client, job_id, timeout=HANG_S):
    deadline = time.time() + timeout
    while time.time() < deadline:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled", "interrupted"):
            return job
        time.sleep(0.5)
    raise AssertionError(f"job {job_id} still {job['status']}")


def wait_running(client, job_id, timeout=HANG_S):
    deadline = time.time() + timeout
    while client.get(f"/api/jobs/{job_id}").json()["status"] != "running" and time.time() < deadline:
        time.sleep(0.2)


def test_job_params_are_validated_at_submission(client):
    assert client.post("/api/jobs", json={"kind": "train", "params": {"model": "transformer"}}).status_code == 422
    assert "unknown" in client.post("/api/jobs", json={"kind": "train", "params": {"colour": 1}}).json()["detail"]
    assert client.post("/api/jobs", json={"kind": "train", "params": {"epochs": -3}}).status_code == 422
    job = client.post("/api/jobs", json={"kind": "train", "params": {"epochs": 3}}).json()
    params = job["params"]
    assert params["preset"] == "teachbench" and params["rows"] == 30_000 and params["refine"] is True
    assert params["learning_rate"] == 1e-3 and job["status"] == "queued"
    thesis = client.post("/api/jobs", json={"kind": "train", "params": {"preset": "thesis", "epochs": 3}}).json()
    assert thesis["params"]["rows"] == 150_528 and thesis["params"]["input_mode"] == "pixel"
    assert thesis["params"]["synthesise"] == 0 and thesis["params"]["refine"] is False
    assert client.post("/api/jobs", json={"kind": "train", "params": {"preset": "magic"}}).status_code == 422
    kinds = client.get("/api/jobs/kinds").json()
    assert kinds["pipeline"]["presets"]["thesis"]["rows"] == 150_528
    assert kinds["train"]["fields"]["preset"] == {
        "type": "choice",
        "choices": ["teachbench", "thesis"],
        "default": "teachbench",
        "description": kinds["train"]["fields"]["preset"]["description"],
    }
    pipeline_models = kinds["pipeline"]["fields"]["model"]["choices"]
    assert (
        "svm" not in pipeline_models
        and "gmr" in pipeline_models
        and "svm" in kinds["train"]["fields"]["model"]["choices"]
    )
    epochs = kinds["train"]["fields"]["epochs"]
    assert (epochs["type"], epochs["bounds"], epochs["default"]) == ("integer", [1, 10_000], 12)
    methods = kinds["study"]["fields"]["methods"]
    assert methods["type"] == "list" and "promp" in methods["choices"]
    counts = kinds["curve"]["fields"]["counts"]  # a list of whole numbers: the form sends numbers
    assert (counts["type"], counts["items"], counts["default"]) == ("list", "integer", [2, 3, 4, 6, 8, 12])
    assert kinds["train"]["fields"]["learning_rate"]["type"] == "number"
    client.post(f"/api/jobs/{thesis['id']}/cancel")
    cancelled = client.post(f"/api/jobs/{job['id']}/cancel").json()
    assert cancelled["status"] == "cancelled"
    assert client.post(f"/api/jobs/{job['id']}/retry").json()["status"] == "queued"


def test_every_bad_param_is_named_at_once_and_a_job_can_be_estimated_first(client):
    refused = client.post("/api/jobs", json={"kind": "pipeline", "params": {"epochs": 2.5, "rows": 5, "off_grid": -1}})
    detail = refused.json()["detail"]
    assert refused.status_code == 422
    assert "params.epochs: must be a whole number" in detail and "params.rows: must be a number in 100" in detail
    assert "params.off_grid: must be a number in 0" in detail
    assert "params.model" not in detail  # only the bad ones
    assert client.get("/api/jobs").json()["count"] == 0  # nothing queued
    quick = client.post("/api/jobs/estimate", json={"kind": "pipeline", "params": {"rows": 600, "epochs": 2}}).json()
    thesis = client.post("/api/jobs/estimate", json={"kind": "pipeline", "params": {"preset": "thesis"}}).json()
    assert quick["total"] < 180 < thesis["total"]  # the UI asks before starting the long one
    assert thesis["training"] == 2 * 150_528 * 12 / 20_000 and set(thesis) >= {"evaluation", "closed loop", "total"}
    # The closed loop runs again without refinement for a refining model: twice the trials.
    assert quick["closed loop"] == 2 * thesis["closed loop"]
    endless = {"kind": "train", "params": {"epochs": 10_000, "max_minutes": 30}}
    assert client.post("/api/jobs/estimate", json=endless).json()["training"] == 2 * 30 * 60  # stopped at 30 min
    assert client.get("/api/jobs").json()["count"] == 0  # estimating starts nothing


def test_train_evaluate_predict_through_the_worker(tmp_path):
    with make_client(tmp_path, workers=1, example=True) as client:
        train = client.post(
            "/api/jobs", json={"kind": "train", "params": {"rows": 600, "epochs": 2, "input_mode": "bench"}}
        ).json()
        svm = client.post("/api/jobs", json={"kind": "train", "params": {"model": "svm"}}).json()
        done = wait_for(client, train["id"])
        assert done["status"] == "succeeded", done["log"]
        assert [m["epoch"] for m in done["metrics"]] == [1, 2, 1, 2]
        assert [m["series"] for m in done["metrics"]] == ["left gru"] * 2 + ["right gru"] * 2  # a curve per arm
        assert any("left: template and training set" in line for line in done["log"])
        assert wait_for(client, svm["id"])["status"] == "succeeded"
        ids = done["result"]["model_ids"] + wait_for(client, svm["id"])["result"]["model_ids"]
        events = client.get(f"/api/jobs/{train['id']}/events").text
        states = [json.loads(line.removeprefix("data: ")) for line in events.splitlines() if line.startswith("data: ")]
        assert events.startswith("event: job") and states[-1]["status"] == "succeeded"
        evaluate = client.post(
            "/api/jobs", json={"kind": "evaluate", "params": {"model_ids": ids, "off_grid": 1}}
        ).json()
        assert wait_for(client, evaluate["id"])["status"] == "succeeded"
        model = client.get(f"/api/models/{ids[0]}").json()
        assert model["report_data"]["closed_loop"]["rates"]["on_grid"]["overall"]["trials"] == 24
        assert "svm_regions.png" in model["figures"]
        assert client.get(f"/api/models/{ids[0]}/report/svm_regions.png").content[:4] == b"\x89PNG"
        assert client.get(f"/api/models/{ids[0]}/download").status_code == 200
        assert "bench_error_map.png" in model["figures"]
        assert model["evaluation"]["arm"] == model["arm"] and model["evaluation"]["end_effector_mm"]["median"] > 0
        bench_map = client.get(f"/api/models/{ids[0]}/bench-map").json()
        assert bench_map["arm"] == model["arm"] and len(bench_map["xy"]) == len(bench_map["error_mm"]) > 20
        # Every grasp the arm has, the held-out ones too (their demos exist): where its cube stood.
        arm_targets = client.get("/api/targets", params={"arm": model["arm"], "limit": 1000}).json()["data"]
        cubes = [t["cube_xy"] for t in arm_targets]

        def gap_m(xy) -> float:
            return min(math.dist(xy, c) for c in cubes)

        # The first suggestion: the map's worst placement 3 cm from every grasp (where the camera's
        # sightings put a mark and where its cube stood differ by about a millimetre: 2 mm to spare).
        clear = [e for xy, e in zip(bench_map["xy"], bench_map["error_mm"], strict=True) if gap_m(xy) >= 0.032]
        newest = client.get("/api/models/teach-next", params={"arm": model["arm"], "count": 3}).json()
        assert newest["model_id"] == ids[0] and newest["count"] == 3
        assert newest["trained_on_grasps"] == len(bench_map["taught_xy"]) < newest["taught_grasps"] == len(cubes)
        first = newest["data"][0]
        assert first["error_mm"] >= max(clear) and [first["x"], first["y"]] in bench_map["xy"]
        assert all(gap_m([s["x"], s["y"]]) >= 0.028 for s in newest["data"])  # never where demos exist
        assert client.get(f"/api/models/{ids[-1]}/teach-next").status_code == 409  # the hand selector
        assert client.get("/api/models/teach-next", params={"arm": "left", "count": 0}).status_code == 422
        answered = client.post("/api/predict", json=prediction_body())
        assert answered.headers["content-type"] == "application/json"
        predict = PredictResponse.model_validate_json(
            answered.content, strict=True
        ).model_dump()  # encoded by hand: as documented
        assert set(predict) == set(answered.json())
        assert predict["arm"] == "left" and len(predict["trajectory"]) == 25 and "accepted" in predict["safety"]
        log = client.get(f"/api/models/{ids[0]}/trajectories.mcap")
        generated = read_demo_file("model.mcap", log.content)  # one trajectory per sighting of a target
        sightings = sum(
            len(t["observations"])
            for t in client.get("/api/targets", params={"limit": 1000}).json()["data"]
            if t["arm"] == model["arm"]
        )
        assert len(generated) == sightings > 0
        assert all(len(d.samples) == 25 and d.arm == model["arm"] for d, _ in generated)
        assert {labels["model_id"] for _, labels in generated} == {ids[0]}
        pictures = [c.topic for _, c, _ in make_reader(io.BytesIO(log.content)).iter_messages()].count(
            "/camera/mouth/compressed"
        )
        assert pictures == sightings  # each trajectory with the picture it was made from
        assert client.get(f"/api/models/{ids[-1]}/trajectories.mcap").status_code == 409  # the hand selector
        # A method fitted at once has no epochs to count: it says so (the GRU counts its two).
        once = {"kind": "train", "params": {"model": "mdc", "arm": "left", "rows": 600}}
        (mdc,) = wait_for(client, client.post("/api/jobs", json=once).json()["id"])["result"]["model_ids"]
        assert client.get(f"/api/models/{mdc}").json()["metrics"]["one_pass"]
        assert client.get(f"/api/models/{ids[0]}").json()["metrics"]["one_pass"] is False


def test_a_failed_job_leaves_no_artefacts(tmp_path):
    with make_client(tmp_path, workers=1) as client:  # empty database: nothing to train on
        job = client.post("/api/jobs", json={"kind": "train", "params": {"rows": 100, "epochs": 1}}).json()
        done = wait_for(client, job["id"])
        assert done["status"] == "failed" and "no left-arm demonstrations" in done["message"]
        assert any("Traceback" in line for line in done["log"])  # the error and its log are kept
        assert not any((tmp_path / "data" / "artifacts" / "train").glob("*"))
        assert client.get("/api/models").json()["count"] == 0
    assert integrity_ok(tmp_path)


def test_a_job_running_when_the_server_died_is_interrupted_and_retryable(tmp_path):
    from storage.models import Job

    with make_client(tmp_path, workers=0) as client, client.app.state.sessions() as session:
        work = client.app.state.artifacts.new_dir("train")
        client.app.state.artifacts.write(f"{work}/half.pt", b"partial")
        session.add(Job(kind="train", params={}, status="running", result={"workspace": work}))
        session.commit()
    with make_client(tmp_path, workers=0) as client:
        job = client.get("/api/jobs/1").json()
        assert job["status"] == "interrupted" and not (tmp_path / "data" / "artifacts" / work).exists()
        assert client.post("/api/jobs/1/retry").status_code == 201


def test_an_augment_job_makes_downloadable_datasets(tmp_path):
    import io

    import numpy as np

    with make_client(tmp_path, workers=1, example=True) as client:
        job = client.post("/api/jobs", json={"kind": "augment", "params": {"rows": 300, "arm": "right"}}).json()
        done = wait_for(client, job["id"])
        assert done["status"] == "succeeded", done["log"]
        (dataset,) = client.get("/api/datasets").json()
        assert (
            dataset["arm"] == "right" and dataset["rows"] == 300 and dataset["id"] == done["result"]["dataset_ids"][0]
        )
        arrays = np.load(io.BytesIO(client.get(f"/api/datasets/{dataset['id']}/download").content))
        assert arrays["trajectories"].shape == (300, 25, 5)


def test_cancel_stops_a_running_job_and_leaves_nothing(tmp_path):
    # How fast the cancel lands is a benchmark figure (bench/api.py), not an assertion.
    with make_client(tmp_path, workers=1, example=True) as client:
        job = client.post("/api/jobs", json={"kind": "train", "params": {"epochs": 60, "patience": 60}}).json()
        wait_running(client, job["id"])
        client.post(f"/api/jobs/{job['id']}/cancel")
        done = wait_for(client, job["id"])
        assert done["status"] == "cancelled"
        assert not any((tmp_path / "data" / "artifacts" / "train").glob("*"))
        assert client.get("/api/models").json()["count"] == 0
    assert integrity_ok(tmp_path)


def integrity_ok(tmp_path) -> bool:
    """SQLite's own check of its file; on PostgreSQL, that every model and dataset has its
    artefact stored (a killed or failed job left none half made)."""
    import os
    import sqlite3

    url = os.environ.get("TEACHBENCH_DATABASE_URL")
    if url is None:
        with sqlite3.connect(tmp_path / "data" / "teachbench.db") as db:
            return db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.connect() as connection:
        orphans = connection.execute(
            text(
                "SELECT count(*) FROM (SELECT artifact FROM model UNION ALL SELECT artifact FROM dataset) AS made"
                " WHERE NOT EXISTS (SELECT 1 FROM artifact WHERE artifact.path = made.artifact)"
            )
        ).scalar()
    engine.dispose()
    return orphans == 0


def test_a_pipeline_job_runs_to_success_with_progress_and_links_its_results(tmp_path):
    params = {"rows": 400, "epochs": 2, "input_mode": "bench", "off_grid": 1}
    with make_client(tmp_path, workers=1, example=True) as client:
        job = client.post("/api/jobs", json={"kind": "pipeline", "params": params}).json()
        seen = set()
        deadline = time.time() + HANG_S
        while time.time() < deadline:
            state = client.get(f"/api/jobs/{job['id']}").json()
            seen.add(round(state["progress"], 1))
            if state["status"] in ("succeeded", "failed"):
                break
            time.sleep(0.3)
        assert state["status"] == "succeeded", state["log"]
        assert len(seen) >= 3 and state["progress"] == 1.0  # progress was observed moving
        models = client.get("/api/models").json()["data"]
        assert sorted(m["kind"] for m in models) == ["gru", "gru", "svm"]
        assert all(m["job_id"] == job["id"] and m["report"] for m in models)
    assert integrity_ok(tmp_path)


def test_a_worker_killed_mid_job_leaves_it_interrupted_and_a_retry_succeeds(tmp_path):
    import os
    import signal

    from storage.models import Job

    with make_client(tmp_path, workers=1, example=True) as client:
        job = client.post("/api/jobs", json={"kind": "train", "params": {"epochs": 60, "patience": 60}}).json()
        wait_running(client, job["id"])
        with client.app.state.sessions() as session:
            pid = session.get(Job, job["id"]).worker_pid
        os.kill(pid, signal.SIGKILL)  # the worker dies mid-job, as in a crash
        time.sleep(0.5)
    with make_client(tmp_path, workers=1, example=True) as client:
        assert client.get(f"/api/jobs/{job['id']}").json()["status"] == "interrupted"
        assert not any((tmp_path / "data" / "artifacts" / "train").glob("*"))
        retry = client.post(f"/api/jobs/{job['id']}/retry", json={}).json()
        with client.app.state.sessions() as session:  # a small retry: the point is that it runs
            session.get(Job, retry["id"]).params = {**retry["params"], "rows": 300, "epochs": 1, "arm": "left"}
            session.commit()
        assert wait_for(client, retry["id"])["status"] == "succeeded"
    assert integrity_ok(tmp_path)


def test_a_fold_the_data_does_not_make_is_refused_at_submission(tmp_path):
    """Not minutes later in a worker with a traceback (issue 24, item 10)."""
    with make_client(tmp_path, workers=0, example=True) as client:
        for path in ("/api/jobs", "/api/jobs/estimate"):
            refused = client.post(path, json={"kind": "train", "params": {"arm": "left", "fold": 50}})
            assert refused.status_code == 422
            assert "params.fold: the left arm's 12 targets make 10 held-out folds (0–9), not fold 50" in refused.text
        study = client.post("/api/jobs", json={"kind": "study", "params": {"folds": 11}})
        assert study.status_code == 422 and "not 11 folds" in study.text
        assert client.post("/api/jobs", json={"kind": "train", "params": {"fold": 9}}).status_code == 201
        assert client.get("/api/jobs").json()["count"] == 1


def test_models_of_two_jobs_with_the_same_file_name_are_evaluated_each_as_itself(tmp_path):
    """Both jobs write left-gru-augmented-bench.pt: an evaluation of both reads each from its own
    artefact (no folder where one file would overwrite the other) and reports each by its path."""
    with make_client(tmp_path, workers=1, example=True) as client:
        made = []
        for seed in (0, 1):
            params = {"arm": "left", "rows": 600, "epochs": 1, "seed": seed}
            job = client.post("/api/jobs", json={"kind": "train", "params": params}).json()
            made += wait_for(client, job["id"])["result"]["model_ids"]
        evaluate = {"kind": "evaluate", "params": {"model_ids": made, "closed_loop": False}}
        assert wait_for(client, client.post("/api/jobs", json=evaluate).json()["id"])["status"] == "succeeded"
        models = [client.get(f"/api/models/{i}").json() for i in made]
        entries = [m["evaluation"] for m in models]
        assert all(e is not None for e in entries) and entries[0]["name"] != entries[1]["name"]
        assert entries[0]["job"]["seed"] == 0 and entries[1]["job"]["seed"] == 1  # each its own checkpoint
        assert models[0]["metrics"]["end_effector_mm"] != models[1]["metrics"]["end_effector_mm"]


def test_a_hand_selector_without_both_arms_targets_is_refused_at_submission(tmp_path):
    """A study's closed loop (and a train job of the SVM) learns its hand selector from both arms:
    with one arm's targets only, it is refused when submitted, not failed in the worker."""
    with make_client(tmp_path, workers=0, example=True) as client:
        right = [t["id"] for t in client.get("/api/targets?limit=500").json()["data"] if t["arm"] == "right"]
        for target_id in right:
            client.delete(f"/api/targets/{target_id}?force=true")
        study = {"methods": ["mdc"], "arm": "left", "folds": 1}
        refused = client.post("/api/jobs", json={"kind": "study", "params": study})
        assert refused.status_code == 422
        assert "params.off_grid: the hand selector learns from both arms, and the right arm" in refused.text
        svm = client.post("/api/jobs", json={"kind": "train", "params": {"model": "svm"}})
        assert svm.status_code == 422 and "params.model: the hand selector" in svm.text
        without_loop = client.post("/api/jobs", json={"kind": "study", "params": {**study, "off_grid": -1}})
        assert without_loop.status_code == 201 and client.get("/api/jobs").json()["count"] == 1
