"""Shared request dependencies: settings, the database session, artefacts, the scene; the error
responses every route can give.

``SessionDep`` is the only place a request gets a database session from, and every router's
routes are ``SessionRoute``s, which close it. The token, the Host and the Origin are checked
before any route runs (``server.api.guard``).
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine, Iterator
from typing import Annotated, Any
from urllib.parse import unquote

import orjson
from fastapi import Depends, Header, HTTPException, Request, Response, UploadFile
from fastapi.routing import APIRoute
from pydantic import BaseModel
from sqlalchemy.orm import Session

from server.config import Settings
from server.sim.scene import Scene, SceneHolder
from storage.artifacts import ArtifactStore


class ErrorPublic(BaseModel):
    """Every 4xx: ``detail`` names the problem (a list of field errors when the body's shape is
    wrong); ``code``, on a domain refusal, says which kind (``not_found``, ``conflict``,
    ``duplicate_motion``, ``duplicate_target``, ``no_model``, ``stale``, ``invalid``)."""

    detail: str | list[dict[str, Any]]
    code: str | None = None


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
        (429, "Too many wrong tokens or robot connects from this address: Retry-After says when to try again"),
    )
}


# The dependencies that only read the app's state are async: FastAPI runs a sync one in its
# thread pool, a hop (and a wait for the GIL) per dependency per request. A session connects at
# its first query, in the route's own thread; closing it hands the connection back to the pool.


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


SESSIONS = "teachbench.sessions"  # the request scope's list of the sessions get_db opened


async def get_db(request: Request) -> Session:
    """The request's session, closed by its route (a ``SessionRoute``) once the endpoint has
    returned or raised. Not a ``yield`` dependency: FastAPI exits one through an exit stack under
    a shielded cancel scope (a small POST's route took 172 µs with one, 128 µs this way), and
    nearly every request opens a session."""
    opened = request.scope.get(SESSIONS)
    if opened is None:
        raise RuntimeError(f"{request.url.path}: a route that takes a SessionDep must be a SessionRoute")
    session = request.app.state.sessions()
    opened.append(session)
    return session


class SessionRoute(APIRoute):
    """A route that closes the sessions ``get_db`` opened for its request as soon as its endpoint
    has returned or raised, before the answer is sent (as a ``yield`` dependency's exit would be
    on an error). A refused edit's transaction, and the row lock it holds on PostgreSQL, then ends
    before anything else on the event loop runs; sending the answer first (an exception handler
    runs in a worker thread) let the next edit on the loop wait for that lock, for ever."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handle = super().get_route_handler()

        async def handle_then_close(request: Request) -> Response:
            opened: list[Session] = []
            request.scope[SESSIONS] = opened
            try:
                return await handle(request)
            finally:
                for session in opened:
                    session.close()

        return handle_then_close


async def get_artifacts(request: Request) -> ArtifactStore:
    return request.app.state.artifacts


def get_scene(request: Request) -> Iterator[Scene]:
    holder: SceneHolder = request.app.state.scene
    with holder.lock:
        yield holder.scene


MAX_REVIEWER_CHARS = 64  # the history's column


async def get_reviewer(
    x_reviewer: Annotated[
        str | None,
        Header(max_length=200, description="who makes the change, for the demo's history (UTF-8, percent-encoded)"),
    ] = None,
) -> str:
    """The name a label change is kept under: the ``X-Reviewer`` header (the web UI sends the name
    given in its header bar), ``api`` when there is none."""
    name = unquote(x_reviewer or "").strip()
    if len(name) > MAX_REVIEWER_CHARS or not name.isprintable():
        raise HTTPException(422, f"X-Reviewer: a printable name of at most {MAX_REVIEWER_CHARS} characters")
    return name or "api"


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_db)]
ArtifactsDep = Annotated[ArtifactStore, Depends(get_artifacts)]
SceneDep = Annotated[Scene, Depends(get_scene)]
ReviewerDep = Annotated[str, Depends(get_reviewer)]


def json_response(content: dict, headers: dict[str, str] | None = None) -> Response:
    """``content`` (what the route's response model describes, made or read by the server) as
    JSON, rendered by orjson without validating it again: a page of 25 demos in 34 µs where
    pydantic took 134 µs, a predict's trajectory in 5 µs where validating and the stdlib took
    0.21 ms. Datetimes come out as pydantic writes them (UTC, ``Z``), arrays as lists, NaN as
    null."""
    body = orjson.dumps(content, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_UTC_Z)
    return Response(body, media_type="application/json", headers=headers)


def read_upload(upload: UploadFile, settings: Settings, field: str) -> bytes:
    """An uploaded file's bytes (call from a sync route: it reads the spooled file); 413 naming
    ``field`` if it is over the upload limit."""
    limit = int(settings.max_upload_mb * 1024 * 1024)
    data = upload.file.read(limit + 1)
    if len(data) > limit:
        raise HTTPException(413, f"{field}: larger than the {settings.max_upload_mb:g} MB upload limit")
    return data
