"""The typed number field's drafts, Enter and its grace, driven as viser drives it.

viser calls the field's callbacks with events from one browser's messages; here a minimal
stand-in for viser's GUI API delivers the same events in the orders the browser's 50 ms
throttle can produce (`web_panels/number_field.py`'s docstring). No timing is measured: the
grace window is set long, and each test says which order of messages it plays."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any

import pytest

from web_panels import number_field
from web_panels.guard import Guard
from web_panels.number_field import NumberField


class _Handle:
    def __init__(self, value: Any = "") -> None:
        self.value, self.label, self.visible, self.disabled, self.content = (
            value,
            "",
            True,
            False,
            "",
        )
        self.update_cbs: list = []
        self.submit_cbs: list = []

    def on_update(self, fn):
        self.update_cbs.append(fn)
        return fn

    def on_submit(self, fn):
        self.submit_cbs.append(fn)
        return fn

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class _Gui:
    def __init__(self) -> None:
        self.text: _Handle | None = None
        self.form: _Handle | None = None

    def add_form(self, _title):
        self.form = _Handle()
        return self.form

    def add_text(self, label, value, hint=None):
        self.text = _Handle(value)
        return self.text

    def add_markdown(self, content, visible=True):
        h = _Handle()
        h.content, h.visible = content, visible
        return h


@dataclass
class _Client:
    client_id: int

    def add_notification(self, **_kw):  # a toast: not looked at here
        return _Handle()


class _Server:
    def get_clients(self):
        return {}


@dataclass
class _Event:
    client: Any


@pytest.fixture
def field(monkeypatch):
    monkeypatch.setattr(number_field, "SUBMIT_GRACE_S", 60.0)  # any order below is "within"
    gui = _Gui()
    f = NumberField(gui, Guard(_Server()), "gain [1/s]", 8.0, lo=0.1, hi=50.0)
    committed: list[float] = []
    f.on_update(lambda e: committed.append(e.target.value))
    return f, gui, committed


def _type(gui: _Gui, text: str, client: _Client) -> None:
    """The browser's text message: the field's text is set, then its update callbacks run."""
    gui.text.value = text
    for cb in gui.text.update_cbs:
        cb(_Event(client))


def _enter(gui: _Gui, client: _Client) -> None:
    for cb in gui.form.submit_cbs:
        cb(_Event(client))


def test_keys_typed_right_after_an_enter_that_committed_a_draft_stay_a_draft(field) -> None:
    """'7' typed, Enter (the draft committed), then '6.5' typed: 6.5 is a draft, not a commit.
    The Enter used to find its draft already committed by the flush every action does first,
    took itself for an Enter ahead of its keys and committed the next keys within the grace."""
    f, gui, committed = field
    a = _Client(0)
    _type(gui, "7", a)
    assert f.dirty and committed == []
    _enter(gui, a)
    assert committed == [7.0] and not f.dirty and gui.text.value == "7.0"
    _type(gui, "6.5", a)
    assert committed == [7.0], "keys typed after a committed Enter were committed"
    assert f.dirty and f.typer_id == 0 and f.value == 7.0


def test_an_enter_ahead_of_its_keys_commits_them_when_they_arrive(field) -> None:
    """The throttle's other order: Enter reaches the server before the keystroke's text; the
    text arriving within the grace is committed as if Enter came after it."""
    f, gui, committed = field
    a = _Client(0)
    _enter(gui, a)  # the text is still the stored 8.0: nothing to commit yet
    assert committed == []
    _type(gui, "12", a)
    assert committed == [12.0] and not f.dirty


def test_another_fields_enter_commits_this_draft_first(field) -> None:
    """Acting elsewhere leaves the field: another guarded action of the same browser commits
    the draft (the flush the own-Enter case skips for its own field only)."""
    f, gui, committed = field
    a = _Client(0)
    _type(gui, "9", a)
    other_gui = _Gui()
    other = NumberField(other_gui, f.guard, "x [mm/s]", 1.0)
    _enter(other_gui, a)
    assert committed == [9.0] and not f.dirty
    assert other.value == 1.0


def test_another_browsers_action_does_not_commit_this_draft(field) -> None:
    f, gui, committed = field
    _type(gui, "9", _Client(0))
    other_gui = _Gui()
    NumberField(other_gui, f.guard, "x [mm/s]", 1.0)
    with contextlib.suppress(Exception):
        _enter(other_gui, _Client(1))
    assert committed == [] and f.dirty and f.typer_id == 0
