"""The checks every request passes before any route reads it (a pure ASGI middleware):

- the Host header names this server (a DNS-rebinding page cannot reach it by another name);
- a write from a browser comes from the app's own origin (no cross-site form posts or fetches);
- who is asking (``server.core.roles``): a bearer token (the bootstrap ``TEACHBENCH_TOKEN`` or a
  personal one) or a browser session's cookie, whose writes must carry its CSRF token; with no
  account in the database, a request without either is the local user. Once accounts exist,
  only the health check, the sign-in and the web UI's files answer without credentials. After 10
  wrong tokens from a client address, that address waits (1 s, then twice as long each time:
  ``server.core.throttle``) before its next token is looked at, a 429 with Retry-After; the
  routes then check the role (``server.api.deps.Needs``);
- the body is no larger than the limit, checked on the declared length and again as it streams;
- the path, the query and a JSON body hold only values ``server.core.values`` keeps (text without
  NUL, lone surrogates or bidi controls; integers in 64 bits; no NaN, no key twice), else a 422
  naming where, before any route reads them: what no route may keep is refused in one place.
"""

from __future__ import annotations

import hmac
import json
import math
from datetime import timedelta
from http.cookies import SimpleCookie
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import anyio
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.config import Settings, host_name
from server.core.roles import BOOTSTRAP, Principal, local_principal
from server.core.throttle import Backoff
from server.core.values import ValueRefused, load_json, text_problem
from server.domain.accounts import SessionLimits, accounts_exist, csrf_matches, seen, session_principal, token_principal

READ_METHODS = ("GET", "HEAD", "OPTIONS")
SESSION_COOKIE = "teachbench_session"
CSRF_HEADER = "x-csrf-token"
PRINCIPAL = "principal"  # the request scope's state key of who is asking
# What answers without credentials once accounts exist: whether the server is up, and signing in.
PUBLIC_PATHS = ("/api/health", "/api/auth/state", "/api/auth/login", "/api/auth/logout")


Refusal = tuple[int, str, dict[str, str], str | None]  # status, detail, headers, code


class BodyTooLarge(Exception):
    """Raised from ``receive`` once the streamed body passes the limit; answered with 413."""


class Guard:
    def __init__(self, app: ASGIApp, settings: Settings, wrong_tokens: Backoff | None = None) -> None:
        self.app = app
        self.settings = settings
        self.hosts = {h.lower() for h in settings.allowed_hosts}
        if settings.host not in ("0.0.0.0", "::", ""):
            self.hosts.add(settings.host.lower())
        self.token = settings.token
        self.wrong_tokens = wrong_tokens or Backoff("wrong tokens")
        self.limits = SessionLimits(
            timedelta(minutes=settings.session_idle_minutes), timedelta(hours=settings.session_max_hours)
        )
        self.accounts_on = False  # once an account exists logins stay on (the last admin cannot go)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        refusal = self.refusal(scope["method"], headers)
        if refusal is None:
            refusal = await self.authenticate(scope, headers)
        if refusal is not None:
            await respond(send, *refusal)
            return
        limit = self.body_limit(headers)
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > limit:
            await respond(send, 413, f"the request body is larger than the {limit / 2**20:g} MB limit")
            return
        refused = address_problem(scope)
        if refused is None and is_json(headers) and scope["method"] not in READ_METHODS:
            body, too_long = await read_body(receive, limit)
            if too_long:
                await respond(send, 413, f"the request body is larger than the {limit / 2**20:g} MB limit")
                return
            try:
                load_json(body) if body else None
            except ValueRefused as error:
                refused = error
            receive = replay(body, receive)
        if refused is not None:
            await respond_refused(send, refused)
            return
        received, started, too_large = 0, False, False
        too_large_detail = f"the request body is larger than the {limit / 2**20:g} MB limit"

        async def counted_receive() -> Message:
            nonlocal received, too_large
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    too_large = True
                    raise BodyTooLarge
            return message

        async def tracked_send(message: Message) -> None:
            nonlocal started
            if too_large:
                # FastAPI turns any error while it reads a body into "400: error parsing the body";
                # the truth, once the streamed body passed the limit, is a 413, whatever it says.
                if not started:
                    started = True
                    await respond(send, 413, too_large_detail)
                return
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except BodyTooLarge:
            if not started:
                await respond(send, 413, too_large_detail)

    def refusal(self, method: str, headers: Headers) -> Refusal | None:
        if host_name(headers.get("host", "")).lower() not in self.hosts:
            return (
                403,
                f"host {headers.get('host', '')!r} is not this server (TEACHBENCH_ALLOWED_HOSTS)",
                {},
                "wrong_host",
            )
        if method in READ_METHODS:
            return None
        origin = headers.get("origin")
        if origin is not None and urlsplit(origin).netloc.lower() != headers.get("host", "").lower():
            return 403, f"writes from another origin ({origin}) are refused", {}, "cross_origin"
        if headers.get("sec-fetch-site") in ("cross-site", "same-site"):
            return 403, "writes from another site are refused", {}, "cross_origin"
        return None

    async def authenticate(self, scope: Scope, headers: Headers) -> Refusal | None:
        """Put who is asking in the request's state, or say why the request is refused."""
        path, write = scope["path"], scope["method"] not in READ_METHODS
        if not path.startswith("/api/"):
            return None  # the web UI's own files: its sign-in page must load
        client = client_address(scope)
        sessions = scope["app"].state.sessions
        scheme, _, given = headers.get("authorization", "").partition(" ")
        principal: Principal | None = None
        if scheme:
            wait = self.wrong_tokens.wait_s(client)
            if wait > 0:
                detail = f"too many wrong tokens from {client}: try again in {math.ceil(wait)} s"
                return 429, detail, {"retry-after": str(math.ceil(wait))}, "throttled"
            given = given.strip()
            if scheme.lower() == "bearer" and self.token and hmac.compare_digest(given.encode(), self.token.encode()):
                principal = BOOTSTRAP
            elif scheme.lower() == "bearer" and given:
                found = self.look_up(sessions, lambda session: token_principal(session, given))
                if found is not None:
                    principal = found[0]
                    if found[1]:
                        await anyio.to_thread.run_sync(self.write_seen, sessions, principal)
            if principal is None:
                self.wrong_tokens.failed(client)
                return 401, "this token is not valid (unknown, revoked, or its account disabled)", BEARER, "bad_token"
            self.wrong_tokens.succeeded(client)
        elif (cookie := session_cookie(headers)) is not None:
            found = self.look_up(sessions, lambda session: session_principal(session, cookie, self.limits))
            if found is None and path not in PUBLIC_PATHS:
                return 401, "your session has ended: sign in again", {}, "session_ended"
            if found is not None:
                principal = found[0]
                if write and not csrf_matches(principal, headers.get(CSRF_HEADER)):
                    return 403, "a signed-in browser's change must carry its X-CSRF-Token", {}, "csrf"
                if found[1]:
                    await anyio.to_thread.run_sync(self.write_seen, sessions, principal)
        elif not self.logins_on(sessions):
            principal = local_principal(writes_need_token=bool(self.token))
            if write and self.token:
                return 401, "this server needs 'Authorization: Bearer <token>' for writes", BEARER, "unauthenticated"
        elif path not in PUBLIC_PATHS:
            return 401, "sign in first (or send 'Authorization: Bearer <token>')", BEARER, "unauthenticated"
        scope.setdefault("state", {})[PRINCIPAL] = principal
        return None

    def logins_on(self, sessions) -> bool:
        if not self.accounts_on:
            self.accounts_on = self.look_up(sessions, accounts_exist)
        return self.accounts_on

    @staticmethod
    def look_up(sessions, read):
        # A read by primary or unique key, on the loop: a hop to a worker thread would cost more.
        with sessions() as session:
            return read(session)

    @staticmethod
    def write_seen(sessions, principal: Principal) -> None:
        with sessions() as session, session.begin():
            seen(session, principal.session_id, principal.token_id)

    def body_limit(self, headers: Headers) -> int:
        # Files stream to disk as they arrive; anything else is parsed in memory, so it gets less room.
        multipart = headers.get("content-type", "").startswith("multipart/")
        return int((self.settings.max_request_mb if multipart else self.settings.max_upload_mb) * 2**20)


BEARER = {"www-authenticate": "Bearer"}


def session_cookie(headers: Headers) -> str | None:
    cookies = SimpleCookie()
    try:
        cookies.load(headers.get("cookie", ""))
    except Exception:  # http.cookies raises CookieError, and others on odd bytes: no session then
        return None
    morsel = cookies.get(SESSION_COOKIE)
    return morsel.value if morsel is not None and morsel.value else None


def client_address(scope: Scope) -> str:
    client = scope.get("client")
    return str(client[0]) if client else "unknown"


def is_json(headers: Headers) -> bool:
    """Whether FastAPI will read the body as JSON (it does when there is no content type)."""
    kind = headers.get("content-type", "").split(";")[0].strip().lower()
    return kind in ("", "application/json") or (kind.startswith("application/") and kind.endswith("+json"))


def address_problem(scope: Scope) -> ValueRefused | None:
    """The first path segment, query name or query value whose text breaks the text rule."""
    for segment in scope["path"].split("/"):
        if (problem := text_problem(segment)) is not None:
            return ValueRefused(("path",), problem)
    query = scope.get("query_string", b"").decode("latin-1")
    for name, value in parse_qsl(query, keep_blank_values=True):  # as Starlette decodes it
        for text in (name, value):
            if (problem := text_problem(text)) is not None:
                return ValueRefused(("query", name if text is value else "(a name)"), problem)
    return None


async def read_body(receive: Receive, limit: int) -> tuple[bytes, bool]:
    """The whole body (a JSON body is parsed in memory anyway), and whether it passed ``limit``."""
    chunks, size = [], 0
    while True:
        message = await receive()
        if message["type"] != "http.request":
            break
        chunk = message.get("body", b"")
        size += len(chunk)
        if size > limit:
            return b"", True
        chunks.append(chunk)
        if not message.get("more_body"):
            break
    return b"".join(chunks), False


def replay(body: bytes, receive: Receive) -> Receive:
    """A ``receive`` that hands the app the body already read, then listens to the client's."""
    sent = False

    async def replayed() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replayed


async def respond_refused(send: Send, refused: ValueRefused) -> None:
    """A 422 shaped as FastAPI's validation errors, naming where and why, never echoing the value."""
    error = {"loc": list(refused.loc), "msg": refused.problem, "type": "value_refused"}
    await respond(send, 422, [error], code="value_refused")


async def respond(
    send: Send, status: int, detail: Any, extra: dict[str, str] | None = None, code: str | None = None
) -> None:
    body = json.dumps({"detail": detail, "code": code}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    headers += [(k.encode(), v.encode()) for k, v in (extra or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
