"""Workers beside the server: concurrent claims, workers in other processes with their own data
directories, jobs of another machine's workers left alone by a restart. Each test runs on SQLite
and on PostgreSQL (``database``); the separate-data-dir test needs PostgreSQL's shared artefacts."""

import multiprocessing
import subprocess
import sys
import time
from contextlib import contextmanager

import pytest

from server.jobs.runner import claim_next
from storage.db import make_engine, session_factory, upgrade
from storage.models import Job
from tests.api.conftest import make_client
from tests.api.factories import prediction_body
from tests.api.test_jobs import wait_for, wait_running

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains


def claim_until_empty(db_url: str, claimed) -> None:
    """One worker's loop without the work: claim, record, finish, until no job is queued."""
    sessions = session_factory(make_engine(db_url))
    while True:
        with sessions() as session:
            job = claim_next(session)
            if job is None:
                return
            claimed.put(job.id)
            job.status = "succeeded"
            session.commit()


def test_four_workers_claiming_forty_jobs_run_each_exactly_once(tmp_path, database):
    url = database or f"sqlite:///{tmp_path / 'queue.db'}"
    engine = make_engine(url)
    upgrade(engine)
    with session_factory(engine)() as session:
        session.add_all([Job(kind="train", params={}) for _ in range(40)])
        session.commit()
    context = multiprocessing.get_context("spawn")
    claimed = context.Queue()
    workers = [context.Process(target=claim_until_empty, args=(url, claimed)) for _ in range(4)]
    for worker in workers:
        worker.start()
    ids = [claimed.get(timeout=120) for _ in range(40)]
    for worker in workers:
        worker.join(timeout=60)
        assert worker.exitcode == 0
    assert sorted(ids) == list(range(1, 41)) and claimed.empty()  # every job once, none twice
    with session_factory(engine)() as session:
        jobs = session.query(Job).all()
        assert {j.status for j in jobs} == {"succeeded"} and all(j.worker_host and j.worker_pid for j in jobs)
    engine.dispose()


@contextmanager
def worker_process(data_dir, database_url):
    """``teachbench worker`` in its own process and data dir; yields once its worker is polling."""
    command = [sys.executable, "-m", "server.cli", "worker", "--database-url", database_url]
    data_dir.mkdir(parents=True)
    log = data_dir / "worker.log"
    with log.open("w") as out:
        process = subprocess.Popen([*command, "--data-dir", str(data_dir)], stdout=out, stderr=subprocess.STDOUT)
    try:
        while ": ready" not in log.read_text():
            assert process.poll() is None, f"the worker exited: {log.read_text()}"
            time.sleep(0.2)
        yield process
    finally:
        process.terminate()
        process.wait(timeout=20)


def test_two_workers_with_their_own_data_dirs_share_jobs_and_results_through_postgresql(tmp_path, database):
    if database is None:
        pytest.skip("workers without a shared disk need the database's artefact store (PostgreSQL)")
    with (
        make_client(tmp_path / "server", workers=0, example=True) as client,
        worker_process(tmp_path / "worker-a", database),
        worker_process(tmp_path / "worker-b", database),
    ):
        # The first job keeps whichever worker takes it busy until it is cancelled, so the second
        # can only go to the other worker.
        long = client.post("/api/jobs", json={"kind": "train", "params": {"epochs": 60, "patience": 60}}).json()
        wait_running(client, long["id"])
        quick = {"kind": "train", "params": {"rows": 300, "epochs": 1, "arm": "left", "input_mode": "bench"}}
        second = wait_for(client, client.post("/api/jobs", json=quick).json()["id"])
        assert second["status"] == "succeeded", second["log"]
        client.post(f"/api/jobs/{long['id']}/cancel")
        assert wait_for(client, long["id"])["status"] == "cancelled"
        third = wait_for(
            client, client.post("/api/jobs", json={"kind": "train", "params": {"model": "svm"}}).json()["id"]
        )
        assert third["status"] == "succeeded", third["log"]
        with client.app.state.sessions() as session:
            hosts = {
                (session.get(Job, j["id"]).worker_host, session.get(Job, j["id"]).worker_pid) for j in (long, second)
            }
        assert len(hosts) == 2  # two workers, one job each
        for job in (second, third):
            (model_id,) = job["result"]["model_ids"]
            download = client.get(f"/api/models/{model_id}/download")  # from the database, not a shared disk
            assert download.status_code == 200 and len(download.content) > 1000
        assert not list((tmp_path / "server" / "data" / "artifacts" / "train").glob("*/*.pt.tmp"))
        served = client.post("/api/predict", json=prediction_body())
        assert served.status_code == 200, served.text  # the server loads what the workers made


def test_a_restart_interrupts_dead_local_workers_jobs_and_silent_remote_ones_only(tmp_path):
    from datetime import UTC, datetime, timedelta

    now = datetime.now(UTC)
    with make_client(tmp_path, workers=0) as client, client.app.state.sessions() as session:
        session.add(
            Job(
                kind="train",
                params={},
                status="running",
                worker_host="gpu-box",
                worker_pid=4242,
                started_at=now,
                heartbeat_at=now,
            )
        )
        session.add(Job(kind="train", params={}, status="running", worker_host=None, worker_pid=None))
        session.add(
            Job(
                kind="train",
                params={},
                status="running",
                worker_host="dead-box",
                worker_pid=4242,
                started_at=now - timedelta(hours=2),
                heartbeat_at=now - timedelta(minutes=11),
            )
        )
        session.commit()
    with make_client(tmp_path, workers=0) as client:
        assert client.get("/api/jobs/1").json()["status"] == "running"  # alive elsewhere: left alone
        assert client.get("/api/jobs/2").json()["status"] == "interrupted"
        silent = client.get("/api/jobs/3").json()  # silent for 11 minutes (more than 10)
        assert silent["status"] == "interrupted" and "worker on dead-box stopped reporting" in silent["message"]


def test_a_running_jobs_reports_refresh_its_heartbeat(tmp_path, database, monkeypatch):
    from datetime import UTC, datetime, timedelta

    from server.jobs import runner

    engine = make_engine(database or f"sqlite:///{tmp_path / 'beat.db'}")
    upgrade(engine)
    sessions = session_factory(engine)
    with sessions() as session:
        session.add(Job(kind="train", params={}))
        session.commit()
        job = claim_next(session)
        assert job.heartbeat_at is not None and job.worker_host == runner.HOST
        job.heartbeat_at = claimed_beat = datetime.now(UTC) - timedelta(hours=1)
        session.commit()
        monkeypatch.setattr(runner, "HEARTBEAT_S", 0.0)  # every report beats, rather than every 10 s
        runner.JobReporter(session, job)(0.5, "half way", None)
    with sessions() as session:
        assert session.get(Job, job.id).heartbeat_at > claimed_beat
    engine.dispose()
