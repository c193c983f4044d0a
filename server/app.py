"""create_app(settings): the FastAPI application."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from server.api import examples, robot
from server.api.deps import SceneHolder
from server.config import Settings
from server.example_data import BUNDLED_EXAMPLE_DIR
from server.formats import load_data_dir

WEBUI_DIR = Path(__file__).resolve().parent.parent / "webui"


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        app.state.scene = SceneHolder()
        app.state.examples = load_data_dir(BUNDLED_EXAMPLE_DIR) if settings.example else None
        yield
        app.state.scene.scene.close()

    app = FastAPI(title="teachbench", version="0.1.0", lifespan=lifespan)
    app.state.settings = settings

    @app.get("/api/health", tags=["health"])
    def health() -> dict:
        return {"status": "ok", "example_data": settings.example}

    app.include_router(robot.router)
    app.include_router(examples.router)
    app.mount("/", StaticFiles(directory=WEBUI_DIR, html=True), name="webui")
    return app
