"""The root of the project's exceptions: every exception class Duet defines is a `DuetError`.

A caller can so tell the project's own refusals and failures from anything else. Each class keeps
its other base as well (`class PresetError(DuetError, ValueError)`), so an `except ValueError`
catches it as before. This module sits in `scenes`, the bottom layer, because every layer may
import `scenes` (tests/test_architecture.py, PROJECT_LAYERS); it imports nothing.
"""

from __future__ import annotations


class DuetError(Exception):
    """Base of every exception class the project defines."""
