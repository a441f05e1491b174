"""The workbench's door: which HTTP requests and websocket handshakes viser may answer.

The workbench drives the robots, so it must not answer just anyone:
- without a token (loopback only): a request must name this server in `Host` (its loopback
  address or `localhost`, and its port) and a websocket handshake from a browser must come from
  that same origin — a page on another site reaching 127.0.0.1 through a rebound DNS name gets 403;
- with a token (needed off loopback): a request must carry it, as the `duet_token` cookie, as
  `Authorization: Bearer …`, or once in the URL (`/?token=…`), which is exchanged for an HttpOnly
  cookie by a redirect so the token leaves the address bar; the websocket handshake carries the
  cookie. Anything else gets 401 and a line saying how to get in.
At most MAX_CLIENTS websockets are served at once (503 beyond).

viser serves its page and websocket itself (websockets' `serve`) and offers no hook on the
handshake, so `install()` wraps the `serve` call viser makes: every request passes `GatePolicy`
first, then goes on to viser's own handler. Only servers whose handler comes from viser are
wrapped, and a port with no registered policy gets the strict loopback one.
"""

from __future__ import annotations

import hmac
import threading
from collections.abc import Callable
from dataclasses import dataclass
from http import HTTPStatus
from typing import Any
from urllib.parse import parse_qsl, urlencode

import websockets.asyncio.server as ws_server
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from server.bind import bracketed, host_allowed, origin_allowed

COOKIE = "duet_token"
# Browsers (websockets) connected at once: each gets the whole scene streamed, so a few dozen
# would starve the simulation. A slow client's handshake is cut by websockets' open_timeout (10 s).
MAX_CLIENTS = 8
_lock = threading.Lock()
_policies: dict[int, GatePolicy] = {}
_original_serve: Callable[..., Any] | None = None


@dataclass(frozen=True)
class GatePolicy:
    """`names`: host names (no port) the server answers to, None for any (a token guards it);
    `token`: required on every request when set."""

    names: frozenset[str] | None
    token: str | None = None

    @classmethod
    def for_bind(cls, host: str, token: str | None) -> GatePolicy:
        if token:
            return cls(None, token)
        names = {bracketed(host).lower(), "localhost"}
        if host == "localhost":
            names |= {"127.0.0.1", "[::1]"}
        return cls(frozenset(names))

    def check(self, port: int, request: Request) -> Response | None:
        """None: let viser answer; otherwise the refusal (or the token-to-cookie redirect)."""
        allowed = None if self.names is None else frozenset(f"{n}:{port}" for n in self.names)
        headers = request.headers
        if not host_allowed(headers.get("Host"), allowed):
            return _text(HTTPStatus.FORBIDDEN, f"Host {headers.get('Host')!r} is not this server")
        upgrade = headers.get("Upgrade", "").lower() == "websocket"
        if upgrade and not origin_allowed(headers.get("Origin"), allowed):
            return _text(HTTPStatus.FORBIDDEN, "websocket Origin is not this server's")
        if self.token is None:
            return None
        path, _, query = request.path.partition("?")
        params = parse_qsl(query, keep_blank_values=True)
        given = dict(params).get("token")
        if given is not None and not upgrade:
            if not self._matches(given):
                return _text(HTTPStatus.UNAUTHORIZED, "wrong token")
            rest = urlencode([(k, v) for k, v in params if k != "token"])
            cookie = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            location = path + (f"?{rest}" if rest else "")
            return Response(
                HTTPStatus.SEE_OTHER.value,
                "See Other",
                Headers([("Location", location), ("Set-Cookie", cookie), ("Content-Length", "0")]),
                b"",
            )
        if self._matches(_cookie(headers.get("Cookie"))) or self._matches(
            _bearer(headers.get("Authorization"))
        ):
            return None
        return _text(
            HTTPStatus.UNAUTHORIZED,
            "this workbench needs its token: open it once as http://HOST:PORT/?token=YOUR_TOKEN",
        )

    def _matches(self, given: str | None) -> bool:
        assert self.token is not None
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())


def _text(status: HTTPStatus, message: str) -> Response:
    body = (message + "\n").encode()
    headers = Headers(
        [("Content-Type", "text/plain; charset=utf-8"), ("Content-Length", str(len(body)))]
    )
    return Response(status.value, status.phrase, headers, body)


def _cookie(header: str | None) -> str | None:
    for part in (header or "").split(";"):
        name, _, value = part.strip().partition("=")
        if name == COOKIE:
            return value
    return None


def _bearer(header: str | None) -> str | None:
    scheme, _, value = (header or "").partition(" ")
    return value.strip() if scheme.lower() == "bearer" else None


def register(port: int, policy: GatePolicy) -> None:
    """The policy for the viser server about to start on `port` (call before `ViserServer`)."""
    install()
    with _lock:
        _policies[port] = policy


def install() -> None:
    """Wrap websockets' `serve` once per process (idempotent)."""
    global _original_serve
    with _lock:
        if _original_serve is not None:
            return
        _original_serve = ws_server.serve
        ws_server.serve = _gated_serve  # type: ignore[assignment,misc]


def _gated_serve(handler: Callable[..., Any], host: str, port: int, *args: Any, **kw: Any) -> Any:
    assert _original_serve is not None
    if not getattr(handler, "__module__", "").startswith("viser"):
        return _original_serve(handler, host, port, *args, **kw)
    with _lock:
        policy = _policies.get(port) or GatePolicy.for_bind(host, None)
    inner = kw.get("process_request")

    def process_request(connection: Any, request: Request) -> Response | None:
        refusal = policy.check(connection.local_address[1], request)
        if refusal is not None:
            return refusal
        upgrade = request.headers.get("Upgrade", "").lower() == "websocket"
        if upgrade and len(connection.server.connections) >= MAX_CLIENTS:
            return _text(
                HTTPStatus.SERVICE_UNAVAILABLE,
                f"the workbench already has {MAX_CLIENTS} browsers connected; close one",
            )
        return inner(connection, request) if inner is not None else None

    kw["process_request"] = process_request
    return _original_serve(handler, host, port, *args, **kw)
