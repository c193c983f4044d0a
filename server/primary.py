"""What exists once per server, in its primary process: the 3D view, the robot link, the job
runner, the simulated scene (the camera's renders) and the housekeeping.

The API processes beside it (``server.processes``) never import this module: it is where torch,
pybullet and viser come in, which an API process answering from the database has no use for.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Protocol

import torch
import viser
from fastapi import FastAPI
from sqlalchemy import func, select
from sqlalchemy.engine import Engine

from server.config import Settings
from server.core.roles import EXAMPLE_USER
from server.domain.accounts import accounts_exist
from server.domain.data_dirs import import_data_dir
from server.jobs.runner import JobRunner, mark_interrupted
from server.robot.robot_model import robot_errors
from server.robot_link import RobotLink, allowed_entries
from server.sim.example_data import example_dir
from server.sim.scene import SceneHolder
from server.view.access import WriteAccess
from server.view.actions import add_teaching_gui
from server.view.view import TeachView
from storage.db import compact
from storage.models import Demo, Target

COMPACT_EVERY_S = 15 * 60  # WAL checkpoint, and a VACUUM when much of the file is free pages
SWEEP_EVERY_S = 60  # look for running jobs whose worker is gone


class Companions(Protocol):
    """What the primary starts once it serves and stops before it shuts down (``server.processes``)."""

    def start(self, view_port: int | None) -> None: ...
    def stop(self) -> None: ...


def own_url(settings: Settings) -> str:
    """This server's address as a process beside it reaches it (the robot link posts there)."""
    host = "127.0.0.1" if settings.host in ("0.0.0.0", "::", "") else settings.host
    return f"http://{host}:{settings.port}"


def start_view(settings: Settings, sessions, artifacts, holder: SceneHolder) -> TeachView | None:
    if not settings.view:
        return None
    server = viser.ViserServer(host=settings.viser_host, port=settings.viser_port, label="teachbench", verbose=False)
    if server.get_port() != settings.viser_port:  # viser takes the next free port when ours is taken
        print(f"teachbench: port {settings.viser_port} is taken; the 3D view is on {server.get_port()}", flush=True)
    hosts = [*settings.allowed_hosts, settings.viser_host]

    def logins_on() -> bool:
        with sessions() as session:
            return accounts_exist(session)

    access = WriteAccess(server, settings.token, allowed_hosts=hosts, logins_on=logins_on)
    view = TeachView(server, access=access, lighting=settings.view_lighting)
    add_teaching_gui(view, sessions, artifacts, holder)
    return view


async def keep_compact(engine: Engine) -> None:
    while True:
        await asyncio.to_thread(compact, engine)
        await asyncio.sleep(COMPACT_EVERY_S)


async def keep_jobs_honest(sessions, artifacts, silent_after_s: float) -> None:
    """Every minute: a job whose worker died (here) or went silent (elsewhere) becomes interrupted,
    not running for ever."""

    def sweep() -> None:
        with sessions() as session:
            mark_interrupted(session, artifacts, silent_after_s)

    while True:
        await asyncio.sleep(SWEEP_EVERY_S)
        await asyncio.to_thread(sweep)


@asynccontextmanager
async def primary_services(
    app: FastAPI, settings: Settings, engine: Engine, companions: Companions | None
) -> AsyncIterator[None]:
    """Everything the primary holds, on ``app.state``, for as long as it serves: interrupted jobs
    marked, the example data imported into an empty database, the workers, the 3D view and the
    robot link started, then ``companions`` (the API processes) once the view's port is known."""
    # A request's forward pass (the 3D view's, the closed loop's) is a few small matrices:
    # intra-op threads would only spin on the cores the API needs. Workers choose their own.
    torch.set_num_threads(1)
    sessions, artifacts = app.state.sessions, app.state.artifacts
    app.state.scene = SceneHolder(robot_errors(settings.robot_errors))
    with sessions() as session:
        mark_interrupted(session, artifacts, settings.worker_silent_s)
        empty = not session.scalar(select(func.count()).select_from(Demo)) and not session.scalar(
            select(func.count()).select_from(Target)
        )
        if settings.example and empty:
            import_data_dir(session, artifacts, example_dir(settings), EXAMPLE_USER, source="sim")
    runner = JobRunner(
        settings.db_url, str(settings.artifacts_dir), settings.artifact_store, settings.workers, settings.worker_rest_s
    )
    runner.start()
    app.state.job_runner = runner
    app.state.view = start_view(settings, sessions, artifacts, app.state.scene)
    app.state.link = RobotLink(
        own_url(settings),
        settings.data_dir / "robot-outbox",
        allowed_entries(settings.data_dir, settings.robot_addresses),
        settings.robot_connect_s,
    )
    if app.state.view is not None:
        app.state.link.listeners.append(app.state.view.follow)  # the twin
        link_now = app.state.link
        app.state.view.twin = lambda: link_now.url if link_now.connected else None
    # The port the view really listens on, which is not the configured one when that was taken.
    app.state.view_port = app.state.view.server.get_port() if app.state.view is not None else None
    compacting = asyncio.create_task(keep_compact(engine))
    sweeping = asyncio.create_task(keep_jobs_honest(sessions, artifacts, settings.worker_silent_s))
    if companions is not None:
        companions.start(app.state.view_port)
    try:
        yield
    finally:
        if companions is not None:
            companions.stop()
        compacting.cancel()
        sweeping.cancel()
        # On the loop itself: asyncio.to_thread here hung the shutdown once uvicorn had cut open
        # event streams (the server then ignored SIGTERM: tests/api/test_streams.py). Nothing is
        # served any more; it waits only while a recording in progress is finished into a demo.
        app.state.link.close()
        if app.state.view is not None:
            app.state.view.close()
            app.state.view.server.stop()
        runner.stop()
        app.state.scene.scene.close()
