"""Shared request dependencies: settings, the database session, artefacts, the scene, the token.

``SessionDep`` is the only place a request gets a database session from.
"""

from __future__ import annotations

import hmac
import threading
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy.orm import Session

from server.config import Settings
from server.robot.sim import Scene
from storage.artifacts import ArtifactStore


class SceneHolder:
    """One pybullet scene per app; pybullet clients are not thread-safe, so requests take turns."""

    def __init__(self) -> None:
        self.scene = Scene()
        self.lock = threading.Lock()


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


def require_token(request: Request) -> None:
    """Writes need the bearer token when one is configured; reads never do."""
    token = request.app.state.settings.token
    if not token or request.method in ("GET", "HEAD", "OPTIONS"):
        return
    given = request.headers.get("authorization", "")
    if not hmac.compare_digest(given.encode(), f"Bearer {token}".encode()):
        raise HTTPException(401, "this server needs 'Authorization: Bearer <token>' for writes")


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_db)]
ArtifactsDep = Annotated[ArtifactStore, Depends(get_artifacts)]
SceneDep = Annotated[Scene, Depends(get_scene)]


def get_or_404(session: Session, table: type, item_id: int):
    if not 0 < item_id < 2**63:  # beyond the database's integers: cannot exist
        raise HTTPException(404, f"no {table.__tablename__} with id {item_id}")
    row = session.get(table, item_id)
    if row is None:
        raise HTTPException(404, f"no {table.__tablename__} with id {item_id}")
    return row


async def read_upload(upload, settings: Settings, field: str) -> bytes:
    """An uploaded file's bytes; 413 naming ``field`` if it is over the upload limit."""
    limit = int(settings.max_upload_mb * 1024 * 1024)
    data = await upload.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(413, f"{field}: larger than the {settings.max_upload_mb:g} MB upload limit")
    return data
