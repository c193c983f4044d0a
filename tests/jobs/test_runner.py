"""The server's job workers die with it (issue: kill -9 of the server leaves its workers running)."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.waits import until

# Starts robots, servers or workers as processes of their own: make test-fast leaves it out.
pytestmark = pytest.mark.live

PARENT = """
import sys, time
from server.jobs.runner import JobRunner
from storage.db import make_engine, upgrade
upgrade(make_engine(sys.argv[1]))  # a worker needs the schema to poll for jobs
runner = JobRunner(sys.argv[1], sys.argv[2], "directory", 1)
runner.start()
print(runner.processes[0].pid, flush=True)
time.sleep(600)
"""


def alive(pid: int) -> bool:
    """Running, and not a zombie waiting for a reaper (a container's init may never reap it)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_a_worker_exits_when_its_server_is_killed(tmp_path):
    db = f"sqlite:///{tmp_path / 'teachbench.db'}"
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, db, str(tmp_path / "artifacts")], stdout=subprocess.PIPE, text=True
    )
    worker = int(parent.stdout.readline())
    assert alive(worker)
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    until(lambda: not alive(worker), "the worker exiting after its server was killed")


def run_with_result(tmp_path, monkeypatch, result: dict):
    """A job of a kind whose run returns ``result``, run to its end in this process: the job."""
    from server.jobs import runner
    from server.jobs.kind import JobKind
    from server.jobs.params import JobParams
    from storage.artifacts import open_storage
    from storage.models import Job

    kind = JobKind(name="returns", params=JobParams, run=lambda session, work, params, progress, data: result)
    monkeypatch.setattr(runner, "job_kind", lambda name: kind)
    storage = open_storage(f"sqlite:///{tmp_path / 'teachbench.db'}", "directory", tmp_path / "artifacts")
    with storage.sessions() as session:
        job = Job(kind="returns", params={}, status="running", created_by="local")
        session.add(job)
        session.commit()
        job_id = job.id
    runner.run_job(storage.sessions, storage.artifacts, job_id)
    with storage.sessions() as session:
        job = session.get(Job, job_id)
        return job.status, job.message, job.result


def test_a_result_keyed_by_numbers_is_stored_as_json_keys_them(tmp_path, monkeypatch):
    # The curve's tables are keyed by the number of targets taught: json writes the keys as text.
    status, message, result = run_with_result(tmp_path, monkeypatch, {"table": {3: {"served_mm": 4.5}}})
    assert (status, message, result) == ("succeeded", "done", {"table": {"3": {"served_mm": 4.5}}})


def test_a_job_whose_result_cannot_be_stored_ends_failed_and_says_why(tmp_path, monkeypatch):
    # Before: the worker died in the last commit and the job stayed "running" for ever.
    status, message, result = run_with_result(tmp_path, monkeypatch, {"note": "a\x00b"})
    assert status == "failed" and result == {}
    assert message.startswith("its end state could not be stored") and "NUL" in message, message


def maps_torch(pid: int) -> bool:
    """Whether the process has torch's library mapped (it was imported there)."""
    return "libtorch" in Path(f"/proc/{pid}/maps").read_text()


@pytest.mark.trains
def test_a_worker_at_rest_after_a_job_makes_way_for_a_fresh_one_without_torch(tmp_path, capfd):
    from tests.api.conftest import make_client
    from tests.api.test_jobs import wait_for

    printed: list[str] = []

    def says_ready(pid: int) -> bool:  # what a worker prints once it polls for jobs
        printed.append(capfd.readouterr().out)
        return f"worker {pid} on " in "".join(printed)

    train = {"kind": "train", "params": {"arm": "left", "rows": 300, "epochs": 1, "robot_model": "urdf"}}  # a GRU
    with make_client(tmp_path, workers=1, example=True, worker_rest_s=1.0) as client:
        runner = client.app.state.job_runner
        [first] = runner.pids()
        assert wait_for(client, client.post("/api/jobs", json=train).json()["id"])["status"] == "succeeded"
        assert maps_torch(first)  # a job that trains a network imports torch with it
        until(lambda: runner.pids() != [first], "the worker that ran a job making way for a fresh one")
        [fresh] = runner.pids()
        until(lambda: says_ready(fresh), "the fresh worker polling for jobs")
        assert not alive(first) and not maps_torch(fresh)
        job = wait_for(client, client.post("/api/jobs", json=train).json()["id"])  # the fresh one takes jobs
        assert job["status"] == "succeeded" and maps_torch(fresh)


def test_a_job_that_trains_no_network_leaves_its_worker_without_torch(tmp_path):
    from tests.api.conftest import make_client
    from tests.api.test_jobs import wait_for

    lookup = {"kind": "train", "params": {"model": "mdc", "arm": "left", "rows": 600, "robot_model": "urdf"}}
    with make_client(tmp_path, workers=1, example=True, worker_rest_s=3600.0) as client:  # it stays: the same worker
        [worker] = client.app.state.job_runner.pids()
        assert wait_for(client, client.post("/api/jobs", json=lookup).json()["id"])["status"] == "succeeded"
        assert alive(worker) and not maps_torch(worker)


def test_a_crashed_worker_is_replaced(tmp_path):
    from server.jobs.runner import JobRunner
    from storage.db import make_engine, upgrade

    db = f"sqlite:///{tmp_path / 'teachbench.db'}"
    upgrade(make_engine(db))
    runner = JobRunner(db, str(tmp_path / "artifacts"), "directory", 2)
    runner.start()
    try:
        first, second = runner.pids()
        os.kill(first, signal.SIGKILL)
        until(lambda: runner.pids()[0] != first, "a fresh worker in the killed one's place")
        fresh, kept = runner.pids()
        assert kept == second and alive(fresh) and not alive(first)
    finally:
        runner.stop()
    assert not alive(fresh) and not alive(second)  # stopping ends the replacement too
