"""The job runner: a queue in the database and a pool of worker processes.

A worker claims the oldest queued job with a conditional UPDATE (so two workers never take the
same one), runs it, and writes progress, per-epoch metrics and log lines to the job's row as it
goes. Cancelling sets a flag the worker sees at its next progress report (every epoch or step);
the job's artefact directory is then removed. Jobs found ``running`` when the server starts were
cut off by a crash or a kill: they are marked ``interrupted`` and can be retried.
"""

from __future__ import annotations

import multiprocessing
import os
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from server.jobs.kinds import RUNNERS, Workspace
from storage.artifacts import ArtifactStore
from storage.db import make_engine, session_factory
from storage.models import Dataset, Job, Model

POLL_S = 0.5
TERMINAL = ("succeeded", "failed", "cancelled", "interrupted")


class JobCancelled(Exception):
    pass


def mark_interrupted(session: Session, artifacts: ArtifactStore) -> int:
    """Jobs left ``running`` by a previous process: ``interrupted``, their partial files removed."""
    stale = session.scalars(select(Job).where(Job.status == "running")).all()
    for job in stale:
        if job.result.get("workspace"):
            artifacts.remove(job.result["workspace"])
        job.status, job.result, job.finished_at = "interrupted", {}, datetime.now(UTC)
        job.message = "the server stopped while this job ran; retry it"
    session.commit()
    return len(stale)


def claim_next(session: Session) -> Job | None:
    queued = session.scalar(select(Job.id).where(Job.status == "queued").order_by(Job.id).limit(1))
    if queued is None:
        return None
    claimed = session.execute(
        update(Job)
        .where(Job.id == queued, Job.status == "queued")
        .values(status="running", started_at=datetime.now(UTC), worker_pid=os.getpid())
    )
    session.commit()
    return session.get(Job, queued) if claimed.rowcount else None


class JobReporter:
    """What a job kind reports through: progress, per-epoch metrics and log lines into the job's
    row; ``check`` (also run at every report) raises JobCancelled once a cancel was asked for."""

    def __init__(self, session: Session, job: Job) -> None:
        self.session, self.job = session, job

    def check(self) -> None:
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


def run_job(sessions, artifacts: ArtifactStore, job_id: int) -> None:
    """Run one claimed job to its end state."""
    with sessions() as progress_session, sessions() as work_session:
        job = progress_session.get(Job, job_id)
        relative = artifacts.new_dir(job.kind)
        job.result = {"workspace": relative}  # committed before the directory exists: a kill
        progress_session.commit()  # at any point after this leaves a name to clean up
        workspace = Workspace(artifacts, relative)

        report = JobReporter(progress_session, job)

        try:
            result = RUNNERS[job.kind](work_session, workspace, dict(job.params), report)
            for table, key in ((Model, "model_ids"), (Dataset, "dataset_ids")):
                for row_id in result.get(key, []):
                    work_session.get(table, row_id).job_id = job.id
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
        progress_session.refresh(job)
        job.status, job.message, job.result = status, message, result
        job.progress = 1.0 if status == "succeeded" else job.progress
        job.finished_at = datetime.now(UTC)
        job.log = [*job.log, *([trace] if trace else []), f"{datetime.now(UTC):%H:%M:%S} {status}: {message}"]
        progress_session.commit()


def worker_main(db_url: str, artifacts_dir: str) -> None:
    import torch

    torch.set_num_threads(max(1, (os.cpu_count() or 2)))
    engine = make_engine(db_url)
    sessions = session_factory(engine)
    artifacts = ArtifactStore(Path(artifacts_dir))
    while True:
        with sessions() as session:
            job = claim_next(session)
        if job is None:
            time.sleep(POLL_S)
            continue
        run_job(sessions, artifacts, job.id)


class JobRunner:
    """Starts and stops the worker processes of one server."""

    def __init__(self, db_url: str, artifacts_dir: str, workers: int) -> None:
        self.db_url, self.artifacts_dir, self.workers = db_url, artifacts_dir, workers
        self.processes: list[multiprocessing.Process] = []

    def start(self) -> None:
        context = multiprocessing.get_context("spawn")  # no forked copies of the server's threads
        for _ in range(self.workers):
            process = context.Process(target=worker_main, args=(self.db_url, self.artifacts_dir), daemon=True)
            process.start()
            self.processes.append(process)

    def stop(self) -> None:
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            process.join(timeout=5)
        self.processes.clear()
