"""The versioned JSON stores of accepted results per cell (base calibration, payload).

One file per kind in the user's config folder (`$DUET_CONFIG_DIR`, default `~/.config/duet`):
`{"schema_version": 1, "cells": {key: entry}}`. Writing is atomic (temporary file in the same
folder, flushed to disk, then `os.replace`), so a crash never leaves half a file; an entry is
replaced whole and the other cells' entries are kept; a file that cannot be read is reported
(the `error` type given, naming the file) and never overwritten.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

STORE_VERSION = 1


def config_dir() -> Path:
    return Path(os.environ.get("DUET_CONFIG_DIR", Path.home() / ".config" / "duet"))


def read_cells(path: Path, error: type[Exception], what: str) -> dict[str, Any]:
    """The whole store (empty when there is no file yet); `what` names its entries."""
    if not path.is_file():
        return {"schema_version": STORE_VERSION, "cells": {}}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise error(f"{path}: not a readable {what} file ({e})") from None
    if not isinstance(data, dict) or data.get("schema_version") != STORE_VERSION:
        raise error(f"{path}: unknown format (expected schema_version {STORE_VERSION})")
    if not isinstance(data.get("cells"), dict):
        raise error(f"{path}: 'cells' must be a table of {what}s")
    return data


def write_cell(
    path: Path,
    key: str,
    entry: dict[str, Any],
    error: type[Exception],
    what: str,
    *,
    keep: int | None = None,
) -> None:
    """Store (replace) the entry of `key`, keeping the others; atomic. `keep`: at most this many
    entries, the ones written last (the file's order is the order of writing)."""
    data = read_cells(path, error, what)  # a corrupt file is reported, not overwritten
    cells = data["cells"]
    cells.pop(key, None)
    cells[key] = entry
    if keep is not None:
        for old in list(cells)[: max(0, len(cells) - keep)]:
            del cells[old]
    text = json.dumps(data, indent=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
