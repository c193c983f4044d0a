"""Shared request dependencies: settings, the database session, artefacts, the scene; the error
responses every route can give.

``SessionDep`` is the only place a request gets a database session from. The token, the Host and
the Origin are checked before any route runs (``server.api.guard``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, UploadFile
from pydantic import BaseModel
from sqlalchemy.orm import Session

from server.config import Settings
from server.robot.sim import Scene, SceneHolder
from storage.artifacts import ArtifactStore


class ErrorPublic(BaseModel):
    """Every 4xx: ``detail`` names the problem (a list of field errors when the body's shape is wrong)."""

    detail: str | list[dict[str, Any]]


ERRORS: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorPublic, "description": text}
    for code, text in (
        (400, "Bad request"),
        (401, "A write without the configured bearer token"),
        (403, "A write from another origin, or a request for another host"),
        (404, "No such item"),
        (409, "Conflicts with the stored state"),
        (413, "Too large"),
        (422, "Invalid input; detail names the field and the problem"),
    )
}


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_db(request: Request) -> Iterator[Session]:
    with request.app.state.sessions() as session:
        yield session


def get_artifacts(request: Request) -> ArtifactStore:
    return request.app.state.artifacts


def get_scene(request: Request) -> Iterator[Scene]:
    holder: SceneHolder = request.app.state.scene
    with holder.lock:
        yield holder.scene


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_db)]
ArtifactsDep = Annotated[ArtifactStore, Depends(get_artifacts)]
SceneDep = Annotated[Scene, Depends(get_scene)]


def read_upload(upload: UploadFile, settings: Settings, field: str) -> bytes:
    """An uploaded file's bytes (call from a sync route: it reads the spooled file); 413 naming
    ``field`` if it is over the upload limit."""
    limit = int(settings.max_upload_mb * 1024 * 1024)
    data = upload.file.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(413, f"{field}: larger than the {settings.max_upload_mb:g} MB upload limit")
    return data
