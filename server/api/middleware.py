"""Pure ASGI middleware: the Host/Origin check, bearer-token access and a request-body size limit.

Pure ASGI (not Starlette's BaseHTTPMiddleware) so that both also cover websockets, the docs and
404s, and so that the size limit can count the body as it streams in.
"""

from __future__ import annotations

import hmac
import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from fastapi import HTTPException

from scenes.errors import DuetError
from server.bind import host_allowed, origin_allowed

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

OPEN_PATHS = frozenset({"/health"})


async def _send_json(send: Send, status: int, body: dict, headers: list | None = None) -> None:
    data = json.dumps(body).encode()
    hdrs = [(b"content-type", b"application/json"), (b"content-length", str(len(data)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": hdrs + (headers or [])})
    await send({"type": "http.response.body", "body": data})


def _header(scope: Scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return v.decode("latin-1")
    return None


async def _refuse_websocket(send: Send, status: int, body: dict, headers: list) -> None:
    """Answer a websocket handshake with a real HTTP status where the server supports it."""
    data = json.dumps(body).encode()
    await send(
        {
            "type": "websocket.http.response.start",
            "status": status,
            "headers": [(b"content-type", b"application/json"), *headers],
        }
    )
    await send({"type": "websocket.http.response.body", "body": data})


class HostGuard:
    """Only requests whose `Host` is one of `allowed` (name:port), and websockets whose `Origin`
    (when a browser sends one) is too; 403 otherwise. Without a token this is what keeps a page
    on another site, reaching 127.0.0.1 through a rebound DNS name, away from the API."""

    def __init__(self, app: ASGIApp, allowed: frozenset[str]) -> None:
        self.app = app
        self.allowed = allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        host = _header(scope, b"host")
        why = None
        if not host_allowed(host, self.allowed):
            why = (
                f"Host {host!r} is not this server's; use one of {', '.join(sorted(self.allowed))}"
            )
        elif scope["type"] == "websocket" and not origin_allowed(
            _header(scope, b"origin"), self.allowed
        ):
            why = f"websocket Origin {_header(scope, b'origin')!r} is not this server's"
        if why is None:
            return await self.app(scope, receive, send)
        body = {"detail": why, "problems": []}
        if scope["type"] == "http":
            return await _send_json(send, 403, body)
        if "websocket.http.response" in scope.get("extensions", {}):
            return await _refuse_websocket(send, 403, body, [])
        await send({"type": "websocket.close", "code": 1008})


class BearerAuth:
    """Every route except /health needs `Authorization: Bearer <token>`."""

    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app = app
        self._token = token.encode()

    def _authorized(self, scope: Scope) -> bool:
        for k, v in scope.get("headers", []):
            if k == b"authorization":
                scheme, _, given = v.partition(b" ")
                # the scheme is case-insensitive (RFC 9110); the token is compared in constant time
                return scheme.lower() == b"bearer" and hmac.compare_digest(given, self._token)
        return False

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket") or scope["path"] in OPEN_PATHS:
            return await self.app(scope, receive, send)
        if self._authorized(scope):
            return await self.app(scope, receive, send)
        body = {
            "detail": "missing or wrong bearer token (header 'Authorization: Bearer <token>')",
            "problems": [],
        }
        challenge = [(b"www-authenticate", b"Bearer")]
        if scope["type"] == "http":
            return await _send_json(send, 401, body, challenge)
        if "websocket.http.response" in scope.get("extensions", {}):
            await _refuse_websocket(send, 401, body, challenge)
        else:
            await send({"type": "websocket.close", "code": 1008})


class BodyTooLarge(DuetError, HTTPException):
    """An HTTPException so that FastAPI's body parsing re-raises it instead of turning it into
    a 400 'error parsing the body'."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body larger than {limit} bytes")


class BodyLimit:
    """413 for a declared Content-Length over the limit, and for a body that turns out larger
    (chunked or lying about its length) while it is being read."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                if not v.isdigit():
                    return await _send_json(
                        send, 422, {"detail": "invalid Content-Length", "problems": []}
                    )
                if int(v) > self.max_bytes:
                    return await _send_json(
                        send, 413, {"detail": BodyTooLarge(self.max_bytes).detail, "problems": []}
                    )
        seen = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return msg

        async def tracking_send(msg: Message) -> None:
            nonlocal started
            started = started or msg["type"] == "http.response.start"
            await send(msg)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as e:  # raised outside FastAPI's handlers (e.g. a route not reading)
            if not started:
                await _send_json(send, 413, {"detail": e.detail, "problems": []})
