"""The checks every request passes before any route reads it (a pure ASGI middleware):

- the Host header names this server (a DNS-rebinding page cannot reach it by another name);
- a write from a browser comes from the app's own origin (no cross-site form posts or fetches);
- a write carries the bearer token when one is configured, checked before the body is read;
- the body is no larger than the limit, checked on the declared length and again as it streams.
"""

from __future__ import annotations

import hmac
import json
from urllib.parse import urlsplit

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.config import Settings, host_name

READ_METHODS = ("GET", "HEAD", "OPTIONS")


class BodyTooLarge(Exception):
    """Raised from ``receive`` once the streamed body passes the limit; answered with 413."""


class Guard:
    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.settings = settings
        self.hosts = {h.lower() for h in settings.allowed_hosts}
        if settings.host not in ("0.0.0.0", "::", ""):
            self.hosts.add(settings.host.lower())
        self.token = settings.token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        refusal = self.refusal(scope["method"], headers)
        if refusal is not None:
            await respond(send, *refusal)
            return
        limit = self.body_limit(headers)
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > limit:
            await respond(send, 413, f"the request body is larger than the {limit / 2**20:g} MB limit")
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

    def refusal(self, method: str, headers: Headers) -> tuple[int, str, dict[str, str]] | None:
        if host_name(headers.get("host", "")).lower() not in self.hosts:
            return 403, f"host {headers.get('host', '')!r} is not this server (TEACHBENCH_ALLOWED_HOSTS)", {}
        if method in READ_METHODS:
            return None
        origin = headers.get("origin")
        if origin is not None and urlsplit(origin).netloc.lower() != headers.get("host", "").lower():
            return 403, f"writes from another origin ({origin}) are refused", {}
        if headers.get("sec-fetch-site") in ("cross-site", "same-site"):
            return 403, "writes from another site are refused", {}
        if self.token:
            scheme, _, given = headers.get("authorization", "").partition(" ")
            if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), self.token.encode()):
                return (
                    401,
                    "this server needs 'Authorization: Bearer <token>' for writes",
                    {"www-authenticate": "Bearer"},
                )
        return None

    def body_limit(self, headers: Headers) -> int:
        # Files stream to disk as they arrive; anything else is parsed in memory, so it gets less room.
        multipart = headers.get("content-type", "").startswith("multipart/")
        return int((self.settings.max_request_mb if multipart else self.settings.max_upload_mb) * 2**20)


async def respond(send: Send, status: int, detail: str, extra: dict[str, str] | None = None) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    headers += [(k.encode(), v.encode()) for k, v in (extra or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
