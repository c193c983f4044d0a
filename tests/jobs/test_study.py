"""The study executors: here one after another, or as tasks on a local Ray instance started by the
test (``ray.init(num_cpus=2)`` in a temp dir; never ``ray stop``, which would stop every Ray
process on the machine)."""

import os
import tempfile
import time
from pathlib import Path

import pytest

from server.jobs.params import validate_params
from server.jobs.study import ArmBench, Configuration, configurations, run_configurations, run_locally, run_on_ray

REPO = Path(__file__).resolve().parents[2]


def scripted_task(marker_dir, configuration, _config, _heartbeat=None):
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


def as_job(c: Configuration):
    return c, None  # the scripted task takes the configuration itself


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


def test_the_grid_is_every_combination_method_first():
    grid = configurations(["gru", "gmr"], ("left", "right"), 2, 3, first_seed=5)
    assert len(grid) == 24 and grid[0] == Configuration("gru", "left", 0, 5) and grid[-1].method == "gmr"
    assert {c.seed for c in grid} == {5, 6, 7}


def test_locally_a_failing_configuration_is_retried_once_and_the_others_are_kept(tmp_path):
    todo = [Configuration("x", "left", fold, 0) for fold in (0, 1)]
    seen = []
    rows = run_locally({"left": str(tmp_path)}, todo, as_job, seen.append, lambda: None, scripted_task)
    assert [(r["fold"], r["status"], r["attempts"]) for r in rows] == [(0, "succeeded", 1), (1, "succeeded", 2)]
    assert seen == rows  # progress per configuration


def test_on_ray_a_dying_task_is_retried_once_then_failed_and_the_others_are_kept(tmp_path, ray_instance):
    todo = [Configuration("x", "left", fold, 0) for fold in (0, 1, 2, 3)]
    rows = run_on_ray(None, {"left": str(tmp_path)}, todo, as_job, lambda row: None, lambda: None, scripted_task)
    by_fold = {r["fold"]: r for r in rows}
    assert {f: r["status"] for f, r in by_fold.items()} == {0: "succeeded", 1: "succeeded", 2: "failed", 3: "succeeded"}
    assert by_fold[1]["attempt"] == 2 and by_fold[3]["attempt"] == 2  # a raise and a death, each retried once
    assert (tmp_path / "x-2").read_text() == "xx"  # tried twice, then given up
    assert by_fold[0]["held_out_median_mm"] == 10.0


def blocking_task(_marker_dir, configuration, _config, _heartbeat=None):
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
        run_on_ray(None, {"left": str(tmp_path)}, todo, as_job, finished.append, check, blocking_task)
    assert [r["seed"] for r in finished] == [0]
    # A task needing both CPUs can only start once the cancelled ones gave theirs back.
    whole = ray_instance.remote(num_cpus=2)(both_cpus_free)
    assert ray_instance.get(whole.remote(), timeout=120) == "free"


def test_a_real_configuration_scores_the_same_here_and_on_ray(ray_instance):
    from server.core.records import load_data_dir
    from server.learning.dataset import arm_data
    from server.sim.example_data import BUNDLED_EXAMPLE_DIR

    benches = {"left": ArmBench(arm_data(load_data_dir(BUNDLED_EXAMPLE_DIR), "left"))}
    todo = [Configuration("gru", "left", fold, 0) for fold in (0, 1)]  # torch and BLAS both in play
    params = validate_params("study", {"rows": 400, "epochs": 1})

    def settings(c):
        return params.training_settings(c.method, c.fold, c.seed)

    here, _ = run_configurations(benches, todo, settings, None, lambda row: None, lambda: None)
    there = run_on_ray(None, benches, todo, settings, lambda row: None, lambda: None)
    there.sort(key=lambda r: r["fold"])
    scores = (
        "held_out_median_mm",
        "held_out_p90_mm",
        "between_median_mm",
        "robustness_growth_mm",
        "jerk_ratio",
        "state_sha256",
    )
    assert [[r[k] for k in scores] for r in here] == [[r[k] for k in scores] for r in there]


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
