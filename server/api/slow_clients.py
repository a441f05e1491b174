"""uvicorn's HTTP/1.1 protocol with a deadline for each request to arrive.

uvicorn's keep-alive timer is reset by every byte, so a client that trickles one header byte at a
time holds a connection (and, at the concurrency limit, the server) for ever. Here a connection
gets `REQUEST_DEADLINE_S` from its opening, or from the end of the previous response, to deliver a
whole request (headers and body); a client that has not is disconnected.
"""

from __future__ import annotations

import asyncio
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol

REQUEST_DEADLINE_S = 10.0


class DeadlineH11Protocol(H11Protocol):
    request_deadline_s = REQUEST_DEADLINE_S

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._deadline: asyncio.TimerHandle | None = None
        self._arm()

    def _arm(self) -> None:
        self._disarm()
        self._waiting_for = self.cycle  # the request that must be replaced by a new, complete one
        self._deadline = self.loop.call_later(self.request_deadline_s, self._too_slow)

    def _disarm(self) -> None:
        if getattr(self, "_deadline", None) is not None:
            self._deadline.cancel()
            self._deadline = None

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        cycle = self.cycle
        if cycle is not None and cycle is not self._waiting_for and not cycle.more_body:
            self._disarm()  # a new request arrived whole

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm()

    def _too_slow(self) -> None:
        self._deadline = None
        # after a websocket upgrade the transport belongs to the websocket protocol
        if self.transport.get_protocol() is self and not self.transport.is_closing():
            self.transport.close()

    def connection_lost(self, exc: Any) -> None:
        self._disarm()
        super().connection_lost(exc)
