"""Presets: load a shipped or user preset into the editor, save the editor as a user preset.

Loading also loads the session (the 3-D cell follows) unless a run is in progress; saving goes
through `save_user_preset` (validated, atomic, refuses shipped names). Edits no file holds are
marked; loading over them, or saving over an existing user preset, asks first (a modal in the
browser that asked); Undo / Redo step through the editor's history; the presence line says how
many browsers are connected and who changed what last.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import viser

from task_library.storage import (
    base_dir_of,
    list_presets,
    load,
    locate,
    save_user_preset,
    user_dir,
)
from web_panels.editor import PresetEditor
from web_panels.form import Form
from web_panels.guard import Guard
from web_panels.session_port import SessionPort

NEW_TASK = "(new task, not saved)"  # the Preset dropdown while the editor holds no file's task


def save_as_name(preset_name: str, from_file: bool) -> str:
    """What Save as offers: a copy's name for a task a file holds, else the task's own name."""
    return f"{preset_name}_copy"[:64] if from_file else preset_name


def preset_names() -> tuple[str, ...]:
    return tuple(dict.fromkeys(e.name for e in list_presets()))  # shipped first, no duplicates


class PresetsPanel:
    def __init__(
        self,
        server: viser.ViserServer,
        guard: Guard,
        editor: PresetEditor,
        form: Form,
        session: SessionPort,
    ) -> None:
        self.guard, self.editor, self.session = guard, editor, session
        self.server = server
        gui = server.gui
        with gui.add_folder("Presets"):
            self.state = gui.add_markdown("")
            self.presence = gui.add_markdown("")
            self.history = gui.add_button_group("Edit", ("Undo", "Redo"))
            self.history.on_click(guard.wrap(self._on_history, "undo/redo"))
            names = preset_names() or (editor.preset.name,)
            initial = editor.preset.name if editor.preset.name in names else names[0]
            self.choice = gui.add_dropdown("Preset", names, initial_value=initial)
            self.load = gui.add_button("Load into editor", icon=viser.Icon.FOLDER_OPEN)
            self.load.on_click(guard.wrap(self._on_load, "load preset"))
            self.description = form.bind_preset(gui.add_text("Description", ""), ("description",))
            self.save_name = gui.add_text("Save as", save_as_name(editor.preset.name, True))
            self.save = gui.add_button("Save user preset", icon=viser.Icon.DEVICE_FLOPPY)
            self.save.on_click(guard.wrap(self._on_save, "save preset"))
        self.modal: Any = None  # the open confirmation (tests)
        self._named: tuple[str, bool] = (editor.preset.name, True)  # (name, a file holds it)
        editor.subscribe(lambda _e: self.show_state())
        editor.subscribe(self._follow_name)
        server.on_client_connect(lambda _c: self.show_state())
        server.on_client_disconnect(lambda _c: self.show_state())
        self.show_state()

    # --- what the operator sees about the editor -------------------------------------------
    def show_state(self) -> None:
        e = self.editor
        if e.dirty:
            self.state.content = "**● unsaved edits** — Save user preset to keep them"
        else:
            self.state.content = f"✓ {e.preset.name}: as its file holds it"
        n = len(self.server.get_clients())
        who = f"{n} browser{'s' if n != 1 else ''} connected"
        note = e.last_edit
        if note is not None:
            by = f"browser {note.client_id}" if note.client_id is not None else "the workbench"
            at = time.strftime("%H:%M:%S", time.localtime(note.time_s))
            who += f" · last change: {note.what} by {by} at {at}"
        self.presence.content = who

    def _follow_name(self, editor: PresetEditor) -> None:
        """A new task (another preset loaded, a proposal) renames what this panel offers: the
        Preset dropdown shows the task's file, or that no file holds it; Save as its name."""
        name, from_file = editor.preset.name, not editor.dirty
        if (name, from_file) == self._named or (not from_file and name == self._named[0]):
            return  # an edit of the same task keeps what the operator may have typed
        self._named = (name, from_file)
        names = preset_names()
        with self.guard.quiet():
            if from_file and name in names:
                if tuple(self.choice.options) != names:
                    self.choice.options = names
                self.choice.value = name
            else:
                self.choice.options = (NEW_TASK, *names)
                self.choice.value = NEW_TASK
            self.save_name.value = save_as_name(name, from_file)

    def _confirm(self, client: Any, title: str, text: str, ok: str, then: Callable[[], None]):
        """Ask `client` in a modal; `then` runs on `ok` (guarded), nothing happens on Cancel."""
        if client is None:  # nobody to ask (a programmatic call): do not risk the edits
            raise ValueError(f"{title}: {text} — confirm in the browser")
        modal = client.gui.add_modal(title)
        self.modal = modal
        with modal:
            client.gui.add_markdown(text)
            buttons = client.gui.add_button_group("Confirm", (ok, "Cancel"))

        def answer(event: Any) -> None:
            modal.close()
            self.modal = None
            if event.target.value == ok:
                then()

        buttons.on_click(self.guard.wrap(answer, title))

    def _on_history(self, event: Any) -> None:
        client_id = getattr(event.client, "client_id", None)
        if event.target.value == "Undo":
            done = self.editor.undo(client_id)
        else:
            done = self.editor.redo(client_id)
        if not done:
            self.guard.notify(
                "Edit", f"nothing to {event.target.value.lower()}", client=event.client
            )

    def _refresh_names(self) -> None:
        names = preset_names()
        if self.choice.value == NEW_TASK:
            names = (NEW_TASK, *names)
        if names and tuple(self.choice.options) != names:
            self.choice.options = names

    def _on_load(self, event: Any) -> None:
        self._refresh_names()
        name = self.choice.value
        if name == NEW_TASK:
            raise ValueError("choose the preset to load in the Preset list")
        if self.editor.dirty:
            self._confirm(
                event.client,
                "Unsaved edits",
                f"The editor has edits no file holds. Load **{name}** and drop them? "
                "(Undo brings them back.)",
                "Load anyway",
                lambda: self._load(name, event.client),
            )
            return
        self._load(name, event.client)

    def _load(self, name: str, client: Any) -> None:
        path, source = locate(name)
        preset = load(name)
        base = base_dir_of(path, source)  # a user preset's uploads/ sit next to it
        self.editor.replace(
            preset, base, what=f"load {name}", client_id=getattr(client, "client_id", None)
        )
        if self.session.snapshot().state in ("idle", "done"):
            self.session.load(preset, base)
            note = "loaded"
        else:
            note = "loaded into the editor; the running preset is kept until Run after it ends"
        self.guard.notify("Preset", f"{name}: {note}", client=client, seconds=4.0)

    def _on_save(self, event: Any) -> None:
        name = self.save_name.value.strip()
        if (user_dir() / f"{name}.toml").is_file():
            self._confirm(
                event.client,
                "Overwrite?",
                f"A user preset **{name}** exists. Replace it with the editor's task?",
                "Overwrite",
                lambda: self._save(name, event.client),
            )
            return
        self._save(name, event.client)

    def _save(self, name: str, client: Any) -> None:
        save_user_preset(self.editor.preset, name)
        client_id = getattr(client, "client_id", None)
        # the editor now holds that preset
        self.editor.edit(lambda d: d.update(name=name), what=f"save as {name}", client_id=client_id)
        self.editor.mark_saved()
        self._refresh_names()
        self.choice.value = name
        self.guard.notify("Preset", f"saved as {name}", client=client, seconds=6.0)
