"""Shared request dependencies: settings, the database session, artefacts, the scene; the error
responses every route can give.

``SessionDep`` is the only place a request gets a database session from, and every router's
routes are ``SessionRoute``s, which close it. The token, the Host and the Origin are checked
before any route runs (``server.api.guard``).
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine, Iterator
from typing import TYPE_CHECKING, Annotated, Any

import orjson
from fastapi import APIRouter, Depends, HTTPException, Request, Response, UploadFile
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from pydantic import BaseModel
from sqlalchemy.orm import Session

from server.api.guard import PRINCIPAL
from server.config import Settings
from server.core.errors import Forbidden, Unauthenticated
from server.core.roles import Principal, Role
from storage.artifacts import ArtifactStore

if TYPE_CHECKING:  # the scene (pybullet) lives in the primary alone
    from server.sim.scene import Scene, SceneHolder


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
        (401, "No valid credentials: sign in, or send a bearer token"),
        (403, "A role that may not do this, a write without its CSRF token, from another origin, or for another host"),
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


class Needs:
    """A route's dependency on the requester's role: who is asking (``server.api.guard`` put them
    in the request's state) if their role is ``role`` or above, else 403 naming the role needed.
    Every write route takes one (``declare_roles`` checks it and writes it in the OpenAPI
    document as ``x-role``)."""

    def __init__(self, role: Role) -> None:
        self.role = role

    async def __call__(self, request: Request) -> Principal:
        principal = request.scope.get("state", {}).get(PRINCIPAL)
        if principal is None:
            raise Unauthenticated("sign in first (or send 'Authorization: Bearer <token>')")
        if not principal.may(self.role):
            raise Forbidden(f"this needs the {self.role.name} role; {principal.name} is a {principal.role.name}")
        return principal


def role_checks(dependant: Dependant) -> Iterator[Needs]:
    """The ``Needs`` among a route's dependencies, however deep."""
    for dependency in dependant.dependencies:
        if isinstance(dependency.call, Needs):
            yield dependency.call
        yield from role_checks(dependency)


PUBLIC = {"x-role": "public"}  # a route's openapi_extra where anyone, signed in or not, may write (sign in)


# A POST route that changes nothing (predict): in its OpenAPI operation, so clients know they may
# repeat it, and so an API process may have the primary answer it again (``server.app.repeatable``).
READS_ONLY_KEY = "x-reads-only"
READS_ONLY = {READS_ONLY_KEY: True}


def declare_roles(router: APIRouter) -> APIRouter:
    """Write each route's role into its OpenAPI operation (``x-role``: reads are ``viewer``); a
    write route without a ``Needs`` (and not ``PUBLIC``) is a programming error, found when the
    app is made. Before the router is included: FastAPI copies the routes' fields then."""
    for route in router.routes:
        if not isinstance(route, APIRoute) or (route.openapi_extra or {}).get("x-role") == "public":
            continue
        needs = list(role_checks(route.dependant))
        if not needs and set(route.methods or ()) - {"GET", "HEAD"}:
            raise RuntimeError(f"{route.path} {sorted(route.methods or ())}: a write route must depend on Needs(role)")
        role = max((n.role for n in needs), default=Role.viewer)
        route.openapi_extra = {**(route.openapi_extra or {}), "x-role": role.name}
    return router


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_db)]
ArtifactsDep = Annotated[ArtifactStore, Depends(get_artifacts)]
SceneDep = Annotated["Scene", Depends(get_scene)]
ViewerDep = Annotated[Principal, Depends(Needs(Role.viewer))]
TeacherDep = Annotated[Principal, Depends(Needs(Role.teacher))]
ReviewerDep = Annotated[Principal, Depends(Needs(Role.reviewer))]
AdminDep = Annotated[Principal, Depends(Needs(Role.admin))]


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
