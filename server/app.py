"""create_app(settings): the FastAPI application."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

import viser
from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles
from sqlalchemy import func, select

from server.api import datasets, demos, jobs, models, recordings, robot, targets, templates, view
from server.api.deps import SceneHolder
from server.config import Settings
from server.example_data import BUNDLED_EXAMPLE_DIR, import_data_dir
from server.jobs.runner import JobRunner, mark_interrupted
from server.view.actions import add_teaching_gui
from server.view.view import TeachView
from storage.artifacts import ArtifactStore
from storage.db import make_engine, session_factory, upgrade
from storage.models import Demo, Target

WEBUI_DIR = Path(__file__).resolve().parent.parent / "webui"


def start_view(settings: Settings, sessions, artifacts, holder) -> TeachView | None:
    if not settings.view:
        return None
    server = viser.ViserServer(host=settings.host, port=settings.viser_port, label="teachbench", verbose=False)
    view = TeachView(server)
    add_teaching_gui(view, sessions, artifacts, holder)
    return view


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.db_url)
        upgrade(engine)
        app.state.sessions = session_factory(engine)
        app.state.artifacts = ArtifactStore(settings.artifacts_dir)
        with app.state.sessions() as session:
            mark_interrupted(session, app.state.artifacts)
            empty = not session.scalar(select(func.count()).select_from(Demo)) and not session.scalar(
                select(func.count()).select_from(Target)
            )
            if settings.example and empty:
                import_data_dir(session, app.state.artifacts, BUNDLED_EXAMPLE_DIR)
        app.state.scene = SceneHolder()
        runner = JobRunner(settings.db_url, str(settings.artifacts_dir), settings.workers)
        runner.start()
        app.state.view = start_view(settings, app.state.sessions, app.state.artifacts, app.state.scene)
        yield
        if app.state.view is not None:
            app.state.view.close()
            app.state.view.server.stop()
        runner.stop()
        app.state.scene.scene.close()
        engine.dispose()

    app = FastAPI(title="teachbench", version="0.1.0", lifespan=lifespan)
    app.state.settings = settings

    @app.get("/api/health", tags=["health"])
    def health() -> dict:
        return {
            "status": "ok",
            "example_data": settings.example,
            "viser_port": settings.viser_port if settings.view else None,
            "token_required": bool(settings.token),
        }

    for module in (robot, demos, recordings, targets, templates, datasets, jobs, models, view):
        app.include_router(module.router)
    app.include_router(models.predict_router)
    app.mount("/", StaticFiles(directory=WEBUI_DIR, html=True), name="webui")
    return app
