"""The job runner: a queue in the database and a pool of worker processes.

A worker claims the oldest queued job with a conditional UPDATE (so two workers never take the
same one), runs it, and writes progress, per-epoch metrics and log lines to the job's row as it
goes. Cancelling sets a flag the worker sees at its next progress report (every epoch or step);
the job's artefact directory is then removed. Jobs found ``running`` when the server starts were
cut off by a crash or a kill: they are marked ``interrupted`` and can be retried.

Workers may run on other machines against the same database (``teachbench worker``): a claim takes
the row ``FOR UPDATE SKIP LOCKED`` on PostgreSQL, so concurrent workers pass over each other's
claims instead of queueing behind them, and each job records its worker's host and pid, so a start
interrupts only the jobs of this host's workers that are gone.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
import os
import socket
import threading
import time
import traceback
from datetime import UTC, datetime
from multiprocessing.process import BaseProcess
from pathlib import Path

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from server.jobs.data import Workspace
from server.jobs.kinds import job_kind
from server.jobs.params import InvalidParams, JobParams
from server.jobs.snapshot import DataSnapshot, save_snapshot
from server.serving import serve_new_models
from storage.artifacts import ArtifactStore, open_storage
from storage.db import make_engine
from storage.models import Calibration, Dataset, DatasetSnapshot, Job, Model

POLL_S = 0.5
# A worker that has run a job and then waited this long for the next one makes way for a fresh
# one: training leaves torch and its libraries in a process (hundreds of MB), and a fresh worker
# holds none of it until it takes a job.
REST_AFTER_S = 60.0
RESTART_AFTER_CRASH_S = 2.0  # a worker that crashes at once (no database) is not restarted in a tight loop
HEARTBEAT_S = 10.0  # how often a running job's row says its worker is alive
ACTIVE = ("queued", "running")
TERMINAL = ("succeeded", "failed", "cancelled", "interrupted")
JOB_STATUSES = (*ACTIVE, *TERMINAL)


class JobCancelled(BaseException):
    """A cancel asked for: not an error, so no ``except Exception`` on its way out catches it."""


HOST = socket.gethostname()


def _worker_gone(job: Job, silent_after_s: float) -> bool:
    """Whether the worker that ran ``job`` is gone: on this host, its process is not alive (a job
    from before hosts were recorded counts as this host's); on another, it has not reported for
    ``silent_after_s`` (its machine died, or the network between)."""
    if job.worker_host not in (None, HOST):
        last = job.heartbeat_at or job.started_at
        return last is not None and (datetime.now(UTC) - last).total_seconds() > silent_after_s
    if job.worker_pid is None or job.worker_host is None:
        return True
    try:
        os.kill(job.worker_pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def mark_interrupted(session: Session, artifacts: ArtifactStore, silent_after_s: float = 600.0) -> int:
    """Jobs left ``running`` by workers that are gone (``_worker_gone``): ``interrupted``, their
    partial files removed. Run at every start and, by the server, every minute."""
    running = session.scalars(select(Job).where(Job.status == "running")).all()
    stale = [j for j in running if _worker_gone(j, silent_after_s)]
    for job in stale:
        if job.result.get("workspace"):
            artifacts.remove(job.result["workspace"])
        job.status, job.result, job.finished_at = "interrupted", {}, datetime.now(UTC)
        where = job.worker_host if job.worker_host not in (None, HOST) else None
        job.message = (
            f"its worker on {where} stopped reporting; retry it"
            if where
            else "its worker stopped (the server or the worker died) while this job ran; retry it"
        )
    session.commit()
    return len(stale)


def claim_next(session: Session) -> Job | None:
    """The oldest queued job, now ``running`` for this worker; None when there is none. (SQLite
    has no row locks: there the conditional update alone keeps a job to one worker.)"""
    oldest = select(Job.id).where(Job.status == "queued").order_by(Job.id).limit(1)
    queued = session.scalar(oldest.with_for_update(skip_locked=True))
    if queued is None:
        session.commit()
        return None
    claimed = session.execute(
        update(Job)
        .where(Job.id == queued, Job.status == "queued")
        .values(
            status="running",
            started_at=datetime.now(UTC),
            heartbeat_at=datetime.now(UTC),
            worker_pid=os.getpid(),
            worker_host=HOST,
        )
    )
    session.commit()
    return session.get(Job, queued) if claimed.rowcount else None  # type: ignore[attr-defined]  # an UPDATE's CursorResult


class JobReporter:
    """What a job kind reports through: progress, per-epoch metrics and log lines into the job's
    row; ``check`` (also run at every report) raises JobCancelled once a cancel was asked for."""

    def __init__(self, session: Session, job: Job) -> None:
        self.session, self.job = session, job
        self.last_beat = time.monotonic()

    def check(self) -> None:
        if time.monotonic() - self.last_beat >= HEARTBEAT_S:
            self.job.heartbeat_at = datetime.now(UTC)
            self.last_beat = time.monotonic()
        # End the session's transaction first: in WAL mode a read transaction keeps seeing the
        # snapshot it began with, so a cancel committed since would stay invisible.
        self.session.commit()
        self.session.refresh(self.job, ["cancel_requested"])
        if self.job.cancel_requested:
            raise JobCancelled

    def __call__(self, fraction: float, message: str, epoch, series: str = "") -> None:
        self.check()
        job = self.job
        job.progress, job.message = float(min(1.0, max(0.0, fraction))), message
        if epoch is not None:
            job.metrics = [
                *job.metrics,
                {
                    "series": series,
                    "epoch": epoch.epoch,
                    "train_loss": epoch.train_loss,
                    "validation_loss": epoch.validation_loss,
                    "elapsed_s": epoch.elapsed_s,
                },
            ]
        job.log = [*job.log, f"{datetime.now(UTC):%H:%M:%S} {message}"][-500:]
        self.session.commit()


def job_data(session: Session, job: Job, params: JobParams) -> DataSnapshot:
    """What the job learns from: the snapshot its params name, or the data now, stored as a
    snapshot (or found among the stored ones, when nothing changed since) and named on the job."""
    if params.snapshot:
        row = session.get(DatasetSnapshot, params.snapshot)
        if row is None:
            raise InvalidParams(f"params.snapshot: no dataset snapshot {params.snapshot}")
        data = DataSnapshot.stored(session, row)
    else:
        data = DataSnapshot.now(session)
        save_snapshot(session, data, job.created_by)
    # Committed now: the snapshot stays named on the job, whatever becomes of the job.
    session.execute(update(Job).where(Job.id == job.id).values(snapshot_id=data.id))
    session.commit()
    return data


def run_job(sessions, artifacts: ArtifactStore, job_id: int) -> None:
    """Run one claimed job to its end state."""
    with sessions() as progress_session, sessions() as work_session:
        job = progress_session.get(Job, job_id)
        relative = artifacts.new_dir(job.kind)
        job.result = {"workspace": relative}  # committed before the directory exists: a kill
        progress_session.commit()  # at any point after this leaves a name to clean up
        workspace = Workspace(artifacts, relative)

        progress = JobReporter(progress_session, job)

        try:
            kind = job_kind(job.kind)
            params = kind.params.model_validate(job.params)
            data = job_data(work_session, job, params)
            kind.check(params, data.targets_per_arm())  # the data may have changed since it was queued
            result = kind.run(work_session, workspace, params, progress, data)
            for table, key in ((Model, "model_ids"), (Dataset, "dataset_ids"), (Calibration, "calibration_ids")):
                for row_id in result.get(key, []):
                    row = work_session.get(table, row_id)
                    row.job_id, row.created_by = job.id, job.created_by
                    if table is Model:
                        row.snapshot_id = data.id
            made = [work_session.get(Model, i) for i in result.get("model_ids", [])]
            serve_new_models(work_session, made, job.id)
            artifacts.publish(work_session, relative)  # the files become artefacts with the rows
            work_session.commit()
            status, message = "succeeded", "done"
            trace = ""
        except JobCancelled:
            work_session.rollback()
            workspace.discard()
            status, message, result, trace = "cancelled", "cancelled", {}, ""
        except Exception as error:  # a failed job must never take the worker down
            work_session.rollback()
            workspace.discard()
            status, message, result = "failed", f"{type(error).__name__}: {error}", {}
            trace = traceback.format_exc(limit=5)
        try:
            finish(progress_session, job, status, message, result, trace)
        except Exception as error:  # the end state itself refused: the job still ends, failed, and says why
            progress_session.rollback()
            why = f"its end state could not be stored: {type(error).__name__}: {error}"
            finish(progress_session, job, "failed", why, {}, "")


def finish(session: Session, job: Job, status: str, message: str, result: dict, trace: str) -> None:
    session.refresh(job)
    job.status, job.message, job.result = status, message, result
    job.progress = 1.0 if status == "succeeded" else job.progress
    job.finished_at = datetime.now(UTC)
    job.log = [*job.log, *([trace] if trace else []), f"{datetime.now(UTC):%H:%M:%S} {status}: {message}"]
    session.commit()


def die_with_parent(parent_pid: int, every_s: float = 1.0) -> None:
    """Exit (at once, mid-job) when the process that started this one is gone, so a server killed
    with SIGKILL leaves no worker training on: its jobs are then its restart's to interrupt."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(every_s)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def worker_main(
    db_url: str,
    artifacts_dir: str,
    store: str = "auto",
    parent_pid: int | None = None,
    rest_after_s: float = REST_AFTER_S,
) -> None:
    """Claim and run jobs until killed (or until ``parent_pid``, the server, is gone); return once
    ``rest_after_s`` have passed since its last job without another (``JobRunner`` starts a fresh
    worker in its place)."""
    if parent_pid is not None:
        die_with_parent(parent_pid)
    # torch's threads, read when a job first imports it (a job that trains no network, an SVM's or
    # a lookup's, never does): every core, whatever torch would count as one.
    os.environ.setdefault("OMP_NUM_THREADS", str(os.cpu_count() or 2))
    storage = open_storage(db_url, store, Path(artifacts_dir), migrate=False)
    sessions, artifacts = storage.sessions, storage.artifacts
    print(f"worker {os.getpid()} on {HOST}: ready", flush=True)
    last_job_ended: float | None = None
    while True:
        with sessions() as session:
            job = claim_next(session)
        if job is None:
            if last_job_ended is not None and time.monotonic() - last_job_ended > rest_after_s:
                storage.engine.dispose()
                return
            time.sleep(POLL_S)
            continue
        run_job(sessions, artifacts, job.id)
        last_job_ended = time.monotonic()


class JobRunner:
    """Starts the worker processes of one server, starts a fresh one in the place of each that
    ends (one at rest after a job, one that crashed), and stops them."""

    def __init__(
        self, db_url: str, artifacts_dir: str, store: str, workers: int, rest_after_s: float = REST_AFTER_S
    ) -> None:
        self.db_url, self.artifacts_dir, self.store, self.workers = db_url, artifacts_dir, store, workers
        self.rest_after_s = rest_after_s
        self.processes: list[BaseProcess] = []
        self.lock = threading.Lock()
        self.stopping = threading.Event()
        self.wake_read, self.wake = multiprocessing.Pipe(duplex=False)  # wakes the keeper on stop
        self.keeper: threading.Thread | None = None

    def _start_one(self) -> BaseProcess:
        context = multiprocessing.get_context("spawn")  # no forked copies of the server's threads
        arguments = (self.db_url, self.artifacts_dir, self.store, os.getpid(), self.rest_after_s)
        process = context.Process(target=worker_main, args=arguments, daemon=True)
        process.start()
        return process

    def start(self) -> None:
        with self.lock:
            self.processes = [self._start_one() for _ in range(self.workers)]
        self.keeper = threading.Thread(target=self._keep_running, name="job-workers", daemon=True)
        self.keeper.start()

    def _keep_running(self) -> None:
        while not self.stopping.is_set():
            with self.lock:
                sentinels = {process.sentinel: process for process in self.processes}
            ended = [
                sentinels[s] for s in multiprocessing.connection.wait([*sentinels, self.wake_read]) if s in sentinels
            ]
            for process in ended:
                process.join()
            if any(process.exitcode != 0 for process in ended):
                self.stopping.wait(RESTART_AFTER_CRASH_S)  # a worker at rest exits 0; a crash waits
            with self.lock:
                if self.stopping.is_set():
                    return
                for process in ended:
                    self.processes[self.processes.index(process)] = self._start_one()

    def pids(self) -> list[int | None]:
        with self.lock:
            return [process.pid for process in self.processes]

    def stop(self) -> None:
        with self.lock:
            self.stopping.set()
            self.wake.send(b"")
            processes = list(self.processes)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=5)
        if self.keeper is not None:
            self.keeper.join(timeout=5)
        with self.lock:
            self.processes.clear()


def run_workers(db_url: str, artifacts_dir: str, store: str, count: int, silent_after_s: float = 600.0) -> None:
    """``teachbench worker``: wait for the server to have made the schema, interrupt the jobs of
    this host's workers that are gone, then run ``count`` workers until SIGTERM or Ctrl-C."""
    import signal

    from sqlalchemy import inspect

    engine = make_engine(db_url)
    while not inspect(engine).has_table("artifact"):  # the newest migration's table
        print("waiting for the server to create the database schema…", flush=True)
        time.sleep(2)
    engine.dispose()
    storage = open_storage(db_url, store, Path(artifacts_dir), migrate=False)
    with storage.sessions() as session:
        mark_interrupted(session, storage.artifacts, silent_after_s)
    storage.engine.dispose()
    runner = JobRunner(db_url, artifacts_dir, store, count)

    def stop(*_) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    runner.start()
    print(f"{count} worker(s) on {HOST} taking jobs from the database", flush=True)
    try:
        assert runner.keeper is not None
        runner.keeper.join()  # until SIGTERM or Ctrl-C: the keeper replaces workers that end
    finally:
        runner.stop()
