"""Callbacks that can fail without hurting anyone.

viser runs callbacks on its thread pool and only *prints* their exceptions, so a bug or a bad
input would vanish from the operator's view. Every callback goes through `Guard`: an exception
becomes a log entry plus a notification to the client that caused it (or to all clients when
there is none, e.g. a pusher-side event), and never propagates into viser or the control loop.

`Guard` also knows when the workbench itself is writing widget values (`quiet()`): viser calls
`on_update` callbacks synchronously on the writing thread, and those echoes must not be taken
for operator edits.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import re
import threading
from collections.abc import Callable, Iterator
from typing import Any

import viser

from task_library.storage import PresetError

log = logging.getLogger("duet.web")


def plain(markdown: str) -> str:
    """A toast's text: viser shows notification bodies as plain text, so the Markdown the
    panels write (**bold**, `code`, *emphasis*, [text](link)) is rendered to what it means."""
    s = re.sub(r"\[([^\]]+)\]\([^)]*\)", r"\1", markdown)
    s = re.sub(r"\*\*(.+?)\*\*|__(.+?)__", lambda m: m.group(1) or m.group(2), s)
    s = re.sub(r"`([^`]*)`", r"\1", s)
    s = re.sub(r"(?<![\w*])\*(?!\s)([^*]+?)(?<!\s)\*(?![\w*])", r"\1", s)
    return s


class Progress:
    """A notification that shows work under way (a spinner, no close timer) until `done` or
    `failed` turns it into the outcome."""

    def __init__(self, handles: list[Any], log_: list[tuple[str, str, bool]]) -> None:
        self._handles, self._log = handles, log_
        self.finished = False

    def _set(self, title: str, body: str, *, color: str | None, seconds: float) -> None:
        self.finished = True
        self._log.append((plain(title), plain(body), False))
        for h in self._handles:
            try:
                h.title, h.body, h.loading, h.color = plain(title), plain(body), False, color
                h.auto_close_seconds = seconds
            except Exception:  # a client that just left
                log.debug("progress update failed")

    def done(self, title: str, body: str, *, seconds: float = 8.0) -> None:
        self._set(title, body, color=None, seconds=seconds)

    def failed(self, title: str, body: str) -> None:
        self._set(title, body, color="red", seconds=15.0)

    def close(self) -> None:
        """Take the spinner away (the failure is reported in a toast of its own)."""
        self.finished = True
        self._log.append(("", "", False))
        for h in self._handles:
            with contextlib.suppress(Exception):
                h.remove()


def _message(e: BaseException) -> str:
    if isinstance(e, (PresetError, ValueError)):
        return str(e)  # input problems: the message names the field (no exception class names)
    return f"{type(e).__name__}: {e}"


class Guard:
    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self._local = threading.local()
        self._drafts: dict[int, Any] = {}  # id → number field with a typed, uncommitted value
        self._drafts_lock = threading.Lock()
        # every progress notification shown: (title, body, loading), in order (tests read it)
        self.progress_log: list[tuple[str, str, bool]] = []

    # --- typed but not yet committed numbers (web_panels.number_field) ----------------------
    def add_draft(self, field: Any) -> None:
        with self._drafts_lock:
            self._drafts[id(field)] = field

    def discard_draft(self, field: Any) -> None:
        with self._drafts_lock:
            self._drafts.pop(id(field), None)

    def has_draft(self, field: Any) -> bool:
        with self._drafts_lock:
            return id(field) in self._drafts

    @property
    def drafts(self) -> list[Any]:
        with self._drafts_lock:
            return list(self._drafts.values())

    def flush_drafts(self, client: viser.ClientHandle | None = None, *, but: Any = None) -> None:
        """Commit every pending draft of the browser that acts (the operator has left the
        field: they act elsewhere), except the draft of `but` (the field acted on, which
        handles its own); another browser's drafts wait for that browser's next action. A
        refused one is reported and the others still commit."""
        acting = getattr(client, "client_id", None)
        for field in self.drafts:
            if field is but:
                continue
            typer = getattr(field, "typer_id", None)
            if acting is not None and typer is not None and typer != acting:
                continue
            try:
                field.commit()
            except Exception as e:
                self.report(e, client, field.label)

    # --- notifications ---------------------------------------------------------------------
    def notify(
        self,
        title: str,
        body: str,
        *,
        client: viser.ClientHandle | None = None,
        color: str | None = None,
        seconds: float | None = 8.0,
    ) -> None:
        """Notify one client, or every connected client when `client` is None (Markdown in
        `title` and `body` is rendered: viser shows them as plain text)."""
        self._show(title, body, client=client, color=color, seconds=seconds, loading=False)

    def _show(
        self,
        title: str,
        body: str,
        *,
        client: viser.ClientHandle | None,
        color: str | None,
        seconds: float | None,
        loading: bool,
    ) -> list[Any]:
        clients = [client] if client is not None else list(self.server.get_clients().values())
        handles = []
        for c in clients:
            try:
                handles.append(
                    c.add_notification(
                        plain(title),
                        plain(body),
                        color=color,
                        auto_close_seconds=seconds,
                        loading=loading,
                        with_close_button=not loading,
                    )
                )
            except Exception:  # a client that just left must not break the others
                log.debug("notification to client %s failed", getattr(c, "client_id", "?"))
        return handles

    @contextlib.contextmanager
    def progress(
        self, title: str, body: str, *, client: viser.ClientHandle | None = None
    ) -> Iterator[Progress]:
        """Show `body` with a spinner while the block runs. The block calls `done` (or
        `failed`) on what it gets; an exception closes it and propagates (the wrapping callback
        reports it in a toast of its own); a block that says nothing closes it as done."""
        self.progress_log.append((plain(title), plain(body), True))
        p = Progress(self._show(title, body, client=client, color=None, seconds=None,
                                loading=True), self.progress_log)  # fmt: skip
        try:
            yield p
        except BaseException:
            p.close()
            raise
        if not p.finished:  # still loading: the block said nothing
            p.done(title, f"{body} done")

    def report(self, e: BaseException, client: viser.ClientHandle | None, what: str) -> None:
        log.warning("%s failed: %s", what, _message(e), exc_info=not isinstance(e, PresetError))
        self.notify(f"{what} failed", _message(e), client=client, color="red", seconds=15.0)

    # --- echo suppression ------------------------------------------------------------------
    @contextlib.contextmanager
    def quiet(self) -> Iterator[None]:
        """Widget writes made inside this block do not run operator callbacks."""
        depth = getattr(self._local, "depth", 0)
        self._local.depth = depth + 1
        try:
            yield
        finally:
            self._local.depth = depth

    @property
    def is_quiet(self) -> bool:
        return getattr(self._local, "depth", 0) > 0

    # --- wrapping --------------------------------------------------------------------------
    def wrap(
        self, fn: Callable[[Any], None], what: str, *, own_draft: Any = None
    ) -> Callable[[Any], None]:
        """A viser callback (event → None) that ignores echoes and reports its errors; it
        commits the acting browser's drafts first, except `own_draft`'s (a field's own Enter:
        the field commits its draft itself, and knows then that the Enter found one)."""

        @functools.wraps(fn)
        def callback(event: Any) -> None:
            if self.is_quiet:
                return
            client = getattr(event, "client", None)
            try:
                if self._drafts:
                    self.flush_drafts(client, but=own_draft)
                fn(event)
            except Exception as e:
                self.report(e, client, what)

        return callback

    def on_update(self, handle: Any, what: str) -> Callable[[Callable[[Any], None]], Any]:
        """Decorator: `@guard.on_update(handle, "z setpoint")`."""
        return lambda fn: handle.on_update(self.wrap(fn, what))

    def on_click(self, handle: Any, what: str) -> Callable[[Callable[[Any], None]], Any]:
        return lambda fn: handle.on_click(self.wrap(fn, what))
