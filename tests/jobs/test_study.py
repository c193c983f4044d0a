"""The executor the study and the curve share: here one after another, in worker processes, or as
tasks on a local Ray instance started by the test (``ray.init(num_cpus=2)`` in a temp dir; never
``ray stop``, which would stop every Ray process on the machine)."""

import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import pytest

from server.evaluation.executor import HERE, Where, run_all
from server.evaluation.method_study import (
    ArmBench,
    Configuration,
    ConfigurationTask,
    configurations,
    on_one_thread,
    run_configurations,
)
from server.jobs.kinds import validate_params
from server.learning.checkpoint import state_fingerprint
from server.learning.pipeline import train_arm_generator

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

REPO = Path(__file__).resolve().parents[2]


def scripted_task(marker_dir, configuration, _check=None):
    """A stand-in for training: fold 1 raises the first time it runs; fold 2 kills its process
    every time; fold 3 kills it the first time only. Attempts are counted in files, across processes."""
    marker = Path(marker_dir) / f"{configuration.method}-{configuration.fold}"
    attempt = len(marker.read_text()) if marker.exists() else 0
    marker.write_text("x" * (attempt + 1))
    if configuration.fold == 1 and attempt == 0:
        raise RuntimeError("a flaky first try")
    if configuration.fold == 2 or (configuration.fold == 3 and attempt == 0):
        os._exit(1)  # the process dies, as with an out-of-memory kill
    return {"held_out_median_mm": 10.0 + configuration.fold, "attempt": attempt + 1}


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray")
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths have a length limit
    with pytest.MonkeyPatch.context() as env:
        # Ray runs its workers at nice 15: on a machine whose cores other work keeps busy they would
        # get a few per cent of a core, and a test of seconds would take most of an hour.
        env.setenv("RAY_worker_niceness", "0")
        ray.init(
            num_cpus=2,
            _temp_dir=temp,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": {"PYTHONPATH": str(REPO)}},
        )
        yield ray
        ray.shutdown()


def on_ray(ray_instance) -> Where:
    return Where(ray_address=ray_instance.get_runtime_context().gcs_address)


def test_the_grid_is_every_combination_method_first():
    grid = configurations(["gru", "gmr"], ("left", "right"), 2, 3, first_seed=5)
    assert len(grid) == 24 and grid[0] == Configuration("gru", "left", 0, 5) and grid[-1].method == "gmr"
    assert {c.seed for c in grid} == {5, 6, 7}


def test_here_a_failing_item_is_retried_once_and_the_others_are_kept(tmp_path):
    todo = [Configuration("x", "left", fold, 0) for fold in (0, 1)]
    seen = []
    outcomes, _ = run_all(scripted_task, str(tmp_path), todo, HERE, seen.append)
    assert [(o.item.fold, o.succeeded, o.attempts) for o in outcomes] == [(0, True, 1), (1, True, 2)]
    assert seen == outcomes  # each outcome as it ends


def test_in_processes_a_raise_is_retried_and_only_a_process_s_own_deaths_count_against_it(tmp_path):
    todo = [Configuration("x", "left", fold, 0) for fold in (0, 1, 2, 3)]
    outcomes, _ = run_all(scripted_task, str(tmp_path), todo, Where(processes=2))
    assert [o.item.fold for o in outcomes] == [0, 1, 2, 3]  # in the items' order
    assert [o.succeeded for o in outcomes] == [True, True, False, True]
    assert outcomes[0].result["held_out_median_mm"] == 10.0
    assert outcomes[1].attempts == 2  # its raise, then its success
    assert "BrokenProcessPool" in outcomes[2].error and outcomes[2].attempts == 2  # died alone twice
    assert outcomes[3].result["held_out_median_mm"] == 13.0  # died once, then ran


def test_on_ray_a_dying_task_is_retried_once_then_failed_and_the_others_are_kept(tmp_path, ray_instance):
    todo = [Configuration("x", "left", fold, 0) for fold in (0, 1, 2, 3)]
    outcomes, _ = run_all(scripted_task, str(tmp_path), todo, on_ray(ray_instance))
    by_fold = {o.item.fold: o for o in outcomes}
    assert {f: o.succeeded for f, o in by_fold.items()} == {0: True, 1: True, 2: False, 3: True}
    assert by_fold[1].result["attempt"] == 2 and by_fold[3].result["attempt"] == 2  # a raise and a death
    assert (tmp_path / "x-2").read_text() == "xx"  # tried twice, then given up
    assert by_fold[0].result["held_out_median_mm"] == 10.0


def blocking_task(_marker_dir, configuration, _check=None):
    """Seed 0 finishes at once; every other seed would hold its CPU for ten minutes."""
    if configuration.seed:
        time.sleep(600)
    return {"held_out_median_mm": 1.0}


def both_cpus_free() -> str:
    return "free"


def test_on_ray_cancel_stops_the_tasks_still_running_or_to_run(tmp_path, ray_instance):
    class Cancelled(BaseException):
        pass

    todo = [Configuration("x", "left", 0, seed) for seed in range(6)]
    finished = []

    def check():
        if finished:
            raise Cancelled

    with pytest.raises(Cancelled):
        run_all(blocking_task, str(tmp_path), todo, on_ray(ray_instance), finished.append, check)
    assert [o.item.seed for o in finished] == [0]
    # A task needing both CPUs can only start once the cancelled ones gave theirs back.
    whole = ray_instance.remote(num_cpus=2)(both_cpus_free)
    assert ray_instance.get(whole.remote(), timeout=120) == "free"


def test_a_real_configuration_scores_the_same_here_in_processes_and_on_ray(ray_instance):
    from server.core.records import load_data_dir
    from server.learning.dataset import arm_data
    from server.sim.example_data import BUNDLED_EXAMPLE_DIR

    benches = {"left": ArmBench(arm_data(load_data_dir(BUNDLED_EXAMPLE_DIR), "left"))}
    params = validate_params("study", {"rows": 400, "epochs": 1})
    todo = [  # torch and BLAS both in play
        ConfigurationTask(c, *on_one_thread(params.training_settings(c.method, c.fold, c.seed)))
        for c in (Configuration("gru", "left", fold, 0) for fold in (0, 1))
    ]
    scores = (
        "held_out_median_mm",
        "held_out_p90_mm",
        "between_median_mm",
        "robustness_growth_mm",
        "jerk_ratio",
        "state_sha256",
    )
    runs = [run_configurations(benches, todo, where)[0] for where in (HERE, Where(processes=2), on_ray(ray_instance))]
    here, *elsewhere = [[[row[k] for k in scores] for row in rows] for rows in runs]
    assert elsewhere == [here, here]
    # The same weights as a train job with those settings on one thread (a study's promise).
    job, config = params.training_settings("gru", 0, 0)
    alone, _ = train_arm_generator(benches["left"].data, job, replace(config, threads=1))
    assert todo[0].config.threads == 1 and state_fingerprint(alone) == runs[0][0]["state_sha256"]


def test_a_study_job_with_a_ray_address_runs_its_configurations_on_the_cluster(tmp_path, ray_instance, monkeypatch):
    from tests.api.conftest import make_client
    from tests.api.test_jobs import wait_for

    address = ray_instance.get_runtime_context().gcs_address
    monkeypatch.setenv("TEACHBENCH_RAY_ADDRESS", address)  # the job worker the server starts inherits it
    params = {"methods": ["mdc"], "arm": "left", "folds": 1, "seeds": 2, "rows": 300, "epochs": 1}
    with make_client(tmp_path, workers=1, example=True) as client:
        job = wait_for(client, client.post("/api/jobs", json={"kind": "study", "params": params}).json()["id"])
    assert job["status"] == "succeeded", job["log"]
    assert job["result"]["executor"] == f"Ray at {address}" and job["result"]["succeeded"] == 2


@pytest.fixture
def two_ray_nodes():
    """A Ray cluster of two nodes on this machine, one CPU each, as two machines would be: a head
    and a node that joins it (``ray.cluster_utils.Cluster``; shut down node by node, never by
    ``ray stop``)."""
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp")) / "ray"
    temp.mkdir()
    with pytest.MonkeyPatch.context() as env:
        env.setenv("RAY_worker_niceness", "0")  # as in ray_instance
        env.setenv("RAY_TMPDIR", str(temp.parent))  # where the cluster notes its address: not /tmp/ray
        node = {"num_cpus": 1, "temp_dir": str(temp), "include_dashboard": False}
        cluster = Cluster(initialize_head=True, head_node_args=node, enable_token_auth=False)
        try:
            cluster.add_node(**node)
            cluster.wait_for_nodes()
            yield cluster
        finally:
            cluster.shutdown()


def test_a_study_on_two_ray_nodes_uses_both_and_its_rows_and_progress_come_back(tmp_path, two_ray_nodes, monkeypatch):
    from tests.api.conftest import make_client
    from tests.api.test_jobs import wait_for

    monkeypatch.setenv("TEACHBENCH_RAY_ADDRESS", two_ray_nodes.address)
    params = {"methods": ["mdc"], "arm": "left", "folds": 1, "seeds": 2, "rows": 300, "epochs": 1}
    with make_client(tmp_path, workers=1, example=True) as client:
        job = wait_for(client, client.post("/api/jobs", json={"kind": "study", "params": params}).json()["id"])
        assert job["status"] == "succeeded", job["log"]
        result = job["result"]
        stored = json.loads((client.app.state.artifacts.path(result["report"]) / "results.json").read_text())
    nodes = {row["node"] for row in result["rows"]}
    assert result["succeeded"] == 2 and result["nodes"] == 2 and len(nodes) == 2  # one configuration on each
    assert stored["rows"] == result["rows"]  # the study's file, written from what came back
    # Each configuration's progress line, as it came back from its node.
    lines = [line for line in job["log"] if "mdc left fold 0 seed" in line]
    assert len(lines) == 2 and all("(Ray node " in line for line in lines), job["log"]
