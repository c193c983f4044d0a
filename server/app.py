"""create_app(settings): the FastAPI application."""

from __future__ import annotations

import contextlib
import math
import re
import tempfile
from contextlib import asynccontextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.api import (
    accounts,
    calibrations,
    datasets,
    demos,
    exports,
    facts,
    jobs,
    link,
    models,
    recordings,
    robot,
    robot_runs,
    serving,
    snapshots,
    targets,
    templates,
    view,
)
from server.api.deps import READS_ONLY_KEY, declare_roles
from server.api.guard import Guard, respond
from server.api.job_events import JobWatcher
from server.config import Settings
from server.core.records import FormatError
from server.core.throttle import Backoff
from server.domain.errors import Conflict, Forbidden, Invalid, NotFound, RobotFailed, Stale, Throttled, Unauthenticated
from server.jobs.params import InvalidParams
from server.learning import generators
from server.primary_only import NeedsPrimary
from server.robot import camera, kinematics
from server.serving import NoModel
from storage.artifacts import open_storage

if TYPE_CHECKING:
    from server.primary import Companions

WEBUI_DIR = Path(__file__).resolve().parent.parent / "webui"


def load_compiled_code() -> None:
    """Compile predict's numba code, or load it from numba's cache on disk, now: a server does it
    before it answers, not in the first request that needs it (the Docker image at build)."""
    for compiled in (kinematics, camera, generators):
        compiled.load_compiled()


METHODS = ("GET", "POST", "PUT", "PATCH", "DELETE")


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """The methods the API takes at ``path``: its routes', the operations its OpenAPI document (the
    contract clients read) lists. A path of its own wins over one with a parameter:
    "/api/demos/bulk" is not a demo id."""
    if not hasattr(app.state, "allowed_methods"):  # asked on every API request: the table is built once
        # From the routes, not from the document: making the document takes most of a second.
        paths: dict[str, set[str]] = {}
        for route in iter_route_contexts(app.routes):  # as the document's maker walks them
            if isinstance(route.original_route, APIRoute) and route.include_in_schema and route.path_format:
                paths.setdefault(route.path_format, set()).update(route.methods or ())

        def methods(*operations: set[str]) -> list[str]:
            return [m for m in METHODS if any(m in ops for ops in operations)]

        literal = {template: methods(ops) for template, ops in paths.items() if "{" not in template}
        parametrised = [
            (re.compile("^" + re.sub(r"\{[^}/]+\}", "[^/]+", template) + "$"), ops)
            for template, ops in paths.items()
            if "{" in template
        ]

        def lookup(path: str) -> list[str]:
            if path in literal:
                return literal[path]
            return methods(*(ops for rx, ops in parametrised if rx.match(path)))

        # A path's answer never changes, and the paths a lab's clients ask differ in a few ids:
        # remembered, a demo's path is not matched against every template on each request again.
        # Only short ones, a bounded number: what a client makes up must not fill the memory.
        app.state.remembered_methods = remembered = lru_cache(maxsize=1024)(lookup)
        app.state.allowed_methods = lambda path: remembered(path) if len(path) <= 128 else lookup(path)
    return app.state.allowed_methods(path)


class ApiMethods:
    """A method an /api/ path does not take is a 405 naming those it does, before routing:
    Starlette would send ``PATCH /api/demos/bulk`` to ``/api/demos/{demo_id}`` (a 422 for the id)
    and ``GET /api/exports`` to the static files (a 404)."""

    def __init__(self, app, api: FastAPI) -> None:
        self.app, self.api = app, api

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "http" and scope["path"].startswith("/api/"):
            method = "GET" if scope["method"] == "HEAD" else scope["method"]
            methods = allowed_methods(self.api, scope["path"])
            if methods and method not in methods:
                detail = f"{scope['method']} is not allowed here (allowed: {', '.join(methods)})"
                await respond(send, 405, detail, {"allow": ", ".join(methods)})
                return
            if scope["method"] == "HEAD":
                with contextlib.suppress(HeadAnswered):
                    await self.app({**scope, "method": "GET"}, receive, headers_only(send))
                return
        await self.app(scope, receive, send)


class HeadAnswered(Exception):
    """Raised from a HEAD's ``send`` at the GET's first body: the answer is complete, and a
    stream (a job's events) need not run on for a client that reads none of it."""


def headers_only(send):
    """A ``send`` that answers HEAD as the GET would, headers (its length too) without the body."""

    async def send_headers(message) -> None:
        if message["type"] == "http.response.body":
            await send({"type": "http.response.body", "body": b""})
            raise HeadAnswered
        await send(message)

    return send_headers


def json_safe(value: Any) -> Any:
    """``value`` (JSON-shaped) with what a JSON text cannot hold written as text: non-finite
    numbers as their names, strings with lone surrogates with those escaped."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, str):
        return value.encode("utf-8", "backslashreplace").decode("utf-8")
    if isinstance(value, dict):
        return {json_safe(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def without_server_paths(message: str, data_dir: Path) -> str:
    """``message`` with the server's own paths (its temp and data folders, where uploads are
    unpacked and kept) left out: a refusal tells a client what was wrong with its request, not
    where the server keeps things. (A library's error, a parquet reader's, may name the file.)"""
    roots = sorted({tempfile.gettempdir(), "/tmp", str(data_dir.resolve())}, key=len, reverse=True)
    pattern = "|".join(re.escape(root.rstrip("/")) for root in roots)
    return re.sub(f"(?:{pattern})(?![^/\\s'\",;)])(?:/[^\\s'\",;)]*)?", "<server>", message)


def add_error_handlers(app: FastAPI) -> None:
    """Domain refusals → 404/409/412/422 with the message as ``detail`` and what kind of refusal
    as ``code`` (a client acts on the code, never on the wording); a 405 names every method the
    path takes (Starlette's names only those of the first route that matched)."""
    for error, status in (
        (Unauthenticated, 401),
        (Forbidden, 403),
        (NotFound, 404),
        (NoModel, 409),
        (Conflict, 409),
        (Stale, 412),
        (FormatError, 422),
        (InvalidParams, 422),
        (Invalid, 422),
        (RobotFailed, 424),
        (Throttled, 429),
    ):
        # async: Starlette runs a sync handler in a worker thread, a hop per refusal for one JSONResponse
        async def handler(request: Request, exc: Exception, status: int = status) -> JSONResponse:
            detail = without_server_paths(str(exc), request.app.state.settings.data_dir)
            wait = getattr(exc, "retry_after_s", None)
            headers = None if wait is None else {"Retry-After": str(math.ceil(wait))}
            return JSONResponse({"detail": detail, "code": getattr(exc, "code", None)}, status, headers=headers)

        app.add_exception_handler(error, handler)

    @app.exception_handler(NeedsPrimary)
    async def from_primary(request: Request, exc: NeedsPrimary) -> Response:
        # Raised only in an API process (server.processes keeps the primary's libraries out of it).
        client = getattr(request.app.state, "primary_client", None)
        if client is not None and repeatable(request):
            return AnswerFromPrimary(client, await request.body())
        why = "this process has no primary" if client is None else "a write is not repeated there"
        detail = f"{request.method} {request.url.path}: {exc}, and {why}"
        return JSONResponse({"detail": detail, "code": exc.code}, 503)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(request: Request, exc: RequestValidationError) -> JSONResponse:
        # A refusal names what it refused: the input it echoes may be what JSON cannot carry (a
        # NaN or an infinity Python's JSON reads, a lone surrogate), so it is echoed as text.
        return JSONResponse({"detail": json_safe(jsonable_encoder(exc.errors()))}, 422)

    @app.exception_handler(StarletteHTTPException)
    async def _(request: Request, exc: StarletteHTTPException):
        if exc.status_code != 405:
            return await http_exception_handler(request, exc)
        methods = allowed_methods(app, request.url.path)
        if not methods and request.url.path.startswith("/api/"):
            return JSONResponse({"detail": f"no API route {request.url.path}"}, 404)
        methods = methods or ["GET", "HEAD"]  # the web UI's static files
        detail = f"{request.method} is not allowed here (allowed: {', '.join(methods)})"
        return JSONResponse({"detail": detail}, 405, headers={"Allow": ", ".join(methods)})


# What lives in the primary process alone: the 3D view, the robot link, the simulated scene (the
# mouth camera's renders).
FORWARDED = ("/api/view", "/api/link", "/api/robot/camera.png")
HOP_BY_HOP = {b"connection", b"keep-alive", b"transfer-encoding", b"te", b"trailer", b"upgrade", b"host"}


@dataclass(frozen=True)
class Primary:
    """For an API process beside the primary (``server.processes``): where the primary answers
    over loopback, and the port its 3D view listens on."""

    url: str
    view_port: int | None


async def relay(client: httpx.AsyncClient, scope, body: bytes, send) -> None:
    """The request of ``scope`` (with ``body``) sent to the primary, and its answer sent back on
    ``send`` as it comes (a stream stays one)."""
    target = scope["raw_path"].decode() + (f"?{scope['query_string'].decode()}" if scope["query_string"] else "")
    headers = [(k, v) for k, v in scope["headers"] if k.lower() not in HOP_BY_HOP - {b"host"}]
    request = client.build_request(scope["method"], target, headers=headers, content=body)
    try:
        response = await client.send(request, stream=True)
    except httpx.TransportError as error:
        await respond(send, 503, f"the primary process does not answer ({type(error).__name__})")
        return
    try:
        kept = [(k, v) for k, v in response.headers.raw if k.lower() not in HOP_BY_HOP]
        await send({"type": "http.response.start", "status": response.status_code, "headers": kept})
        async for chunk in response.aiter_raw():
            await send({"type": "http.response.body", "body": chunk, "more_body": True})
        await send({"type": "http.response.body", "body": b""})
    finally:
        await response.aclose()


class ForwardToPrimary:
    """In an API process: requests for the 3D view and the robot link go to the primary, which
    holds them, and its answer comes back as it is."""

    def __init__(self, app, client: httpx.AsyncClient) -> None:
        self.app, self.client = app, client

    async def __call__(self, scope, receive, send) -> None:
        path = scope.get("path", "")
        if scope["type"] != "http" or not any(path == p or path.startswith(p + "/") for p in FORWARDED):
            await self.app(scope, receive, send)
            return
        body = b""
        while True:  # the guard before this has bounded the body
            message = await receive()
            body += message.get("body", b"")
            if not message.get("more_body"):
                break
        await relay(self.client, scope, body, send)


class AnswerFromPrimary(Response):
    """The primary's answer to the request this process began (its body already read)."""

    def __init__(self, client: httpx.AsyncClient, body: bytes) -> None:
        super().__init__()
        self.client, self.request_body = client, body

    async def __call__(self, scope, receive, send) -> None:
        await relay(self.client, scope, self.request_body, send)


def repeatable(request: Request) -> bool:
    """Whether the primary may answer ``request`` again from the start: a read (GET, HEAD, or a
    route marked ``READS_ONLY``). A write may have committed before it needed the primary."""
    route = request.scope.get("route")
    marked = isinstance(route, APIRoute) and (route.openapi_extra or {}).get(READS_ONLY_KEY) is True
    return request.method in ("GET", "HEAD") or marked


def create_app(
    settings: Settings | None = None, primary: Primary | None = None, companions: Companions | None = None
) -> FastAPI:
    """The app. Alone, or as the primary process with ``companions`` beside it, it holds everything:
    the 3D view, the robot link, the job runner, housekeeping. As an API process beside a
    ``primary``, it answers the API from the database and forwards the rest to the primary."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        load_compiled_code()
        allowed_methods(app, "/api/health")  # the methods table: made before the first request, not in it
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        storage = open_storage(settings.db_url, settings.artifact_store, settings.artifacts_dir)
        engine, app.state.sessions, app.state.artifacts = storage.engine, storage.sessions, storage.artifacts
        app.state.job_watcher = JobWatcher(app.state.sessions)
        app.state.job_watcher.start()
        try:
            if primary is not None:
                app.state.view, app.state.link, app.state.view_port = None, None, primary.view_port
                yield
            else:
                # Imported here, not above: an API process has no use for what the primary holds
                # (torch, pybullet and viser come in with it).
                from server.primary import primary_services

                async with primary_services(app, settings, engine, companions):
                    yield
        finally:
            if primary is not None:
                await app.state.primary_client.aclose()
            await app.state.job_watcher.close()
            engine.dispose()

    app = FastAPI(title="teachbench", version="0.1.0", lifespan=lifespan)
    app.state.settings = settings
    app.add_middleware(ApiMethods, api=app)
    if primary is not None:
        app.state.primary_client = httpx.AsyncClient(base_url=primary.url, timeout=None)
        app.add_middleware(ForwardToPrimary, client=app.state.primary_client)
    app.state.wrong_tokens = Backoff("wrong tokens")  # the guard's, per client address
    app.add_middleware(Guard, settings=settings, wrong_tokens=app.state.wrong_tokens)  # added last: runs first
    add_error_handlers(app)

    @app.get("/api/health", tags=["health"])
    async def health() -> dict:  # on the event loop: answers even when every worker thread is busy
        return {
            "status": "ok",
            "example_data": settings.example,
            "simulated_robot": settings.robot_errors,  # none: exactly its URDF; a seed: a robot with errors
            "viser_port": getattr(app.state, "view_port", None),
            "token_required": bool(settings.token),
        }

    # FastAPI matches a request against every route of every router before it, in order (some
    # 13 µs a router): the routes a lab's browsers call most come first. The prefixes are disjoint.
    app.include_router(declare_roles(models.predict_router))
    for module in (
        demos,
        facts,
        robot,
        calibrations,
        exports,
        recordings,
        targets,
        templates,
        datasets,
        jobs,
        models,
        serving,
        view,
        link,
        robot_runs,
        accounts,
        snapshots,
    ):
        app.include_router(declare_roles(module.router))
    app.mount("/", StaticFiles(directory=WEBUI_DIR, html=True), name="webui")
    return app
