"""Each browser its own move: the move panels (Moves, Directions, Tracking, Stop conditions,
Gains & limits) are built per browser, on viser's per-client GUI (`client.gui`), when it
connects, and removed when it leaves.

Each browser's panels have their own `Form` over an `EditorView` of the shared editor: its own
selected move, the shared preset. Selecting a move in one browser changes nothing in another;
an edit in either changes the preset, and every browser's form is refreshed from it (a field
another browser is typing in keeps its draft and tells that browser, `number_field`). Problems
of the check before Run are shown in every browser's panels (`Form.link`), for its own move.
The panels sit where the shared ones stood in the side panel: their folders' order is taken
from a hidden marker placed there when the workbench is built.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import viser

from web_panels.direction_panel import DirectionPanel
from web_panels.editor import EditorView, PresetEditor
from web_panels.form import Form
from web_panels.guard import Guard
from web_panels.move_settings_panel import MoveSettingsPanel
from web_panels.moves_panel import MovesPanel

log = logging.getLogger("duet.web")


class MoveView:
    """One browser's move panels and the form behind them."""

    def __init__(
        self, client: Any, guard: Guard, editor: PresetEditor, shared: Form, order: float
    ) -> None:
        self.client_id = client.client_id
        self.view = EditorView(editor)
        self.form = Form(self.view, guard)  # type: ignore[arg-type]
        self.moves = MovesPanel(client, guard, self.view, self.form, order=order + 0.1)
        self.directions = DirectionPanel(client, self.form, order=order + 0.2)
        self.move_settings = MoveSettingsPanel(client, self.form, order=order + 0.3)
        shared.link(self.form)

    def close(self, guard: Guard, shared: Form) -> None:
        shared.unlink(self.form)
        self.view.close()
        for field in guard.drafts:  # its half-typed text leaves with it
            if field in self.form.handles():
                guard.discard_draft(field)


class MoveViews:
    """The move panels of every connected browser, by client id."""

    def __init__(
        self, server: viser.ViserServer, guard: Guard, editor: PresetEditor, form: Form
    ) -> None:
        self.guard, self.editor, self.form = guard, editor, form
        self._order = float(server.gui.add_markdown("", visible=False).order)
        self._views: dict[int, MoveView] = {}
        self._lock = threading.Lock()
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    def _connect(self, client: viser.ClientHandle) -> None:
        try:
            view = MoveView(client, self.guard, self.editor, self.form, self._order)
        except Exception:  # a browser that left while its panels were built
            log.exception("building the move panels of client %s failed", client.client_id)
            return
        with self._lock:
            self._views[client.client_id] = view

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self._views.pop(client.client_id, None)
        if view is not None:
            view.close(self.guard, self.form)

    def of(self, client_id: int | None = None) -> MoveView:
        """A browser's move panels; without an id the newest browser's."""
        with self._lock:
            if not self._views:
                raise LookupError("no browser is connected")
            return self._views[max(self._views) if client_id is None else client_id]

    @property
    def views(self) -> list[MoveView]:
        with self._lock:
            return list(self._views.values())
