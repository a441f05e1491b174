"""Reading, validating and saving presets (TOML files).

Shipped presets live in `task_library/presets/` and are read-only. User presets live in a user
folder (`$DUET_USER_PRESETS`, default `presets/` in the user data folder `$DUET_DATA_DIR`,
default `~/.local/share/duet`). Meshes the operator uploads are kept next to them, in `uploads/`
of the user preset folder, and a preset refers to one relative to its own folder
(`uploads/<file>`); live runs write their results under the user data folder. Nothing is ever
written into the working directory. A preset name is a plain
identifier, so no name can escape that folder. Nothing is written unless it validates, and writing
is atomic (temporary file in the same folder, then `os.replace`).
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tomli_w
from pydantic import ValidationError

from scenes.errors import DuetError
from task_library.migration import migrate
from task_library.schema import NAME_PATTERN, SCHEMA_VERSION, Preset

log = logging.getLogger("duet.presets")

SHIPPED_DIR = Path(__file__).resolve().parent / "presets"
MAX_PRESET_BYTES = 256 * 1024
# User presets a folder may hold (each up to MAX_PRESET_BYTES): listing reads every one of them.
DEFAULT_MAX_USER_PRESETS = 500
MAX_USER_PRESETS_ENV = "DUET_MAX_USER_PRESETS"


class PresetError(DuetError, ValueError):
    """A preset could not be read, validated or stored. `problems` lists 'field: message'."""

    def __init__(self, message: str, problems: list[str] | None = None) -> None:
        self.problems = problems or []
        super().__init__(
            message if not self.problems else message + "\n  " + "\n  ".join(self.problems)
        )


class PresetNotFoundError(PresetError, KeyError):
    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class PresetReadOnlyError(PresetError):
    pass


DATA_DIR_ENV = "DUET_DATA_DIR"
UPLOADS = "uploads"  # the user preset folder's subfolder of uploaded meshes


def data_dir() -> Path:
    """The user's data folder: `$DUET_DATA_DIR`, default `~/.local/share/duet`."""
    return Path(os.environ.get(DATA_DIR_ENV, Path.home() / ".local/share/duet"))


def user_dir() -> Path:
    return Path(os.environ.get("DUET_USER_PRESETS", data_dir() / "presets"))


def uploads_dir() -> Path:
    """Where uploaded meshes are kept: `uploads/` of the user preset folder, so that a user
    preset names one as `uploads/<file>`, relative to its own folder."""
    return user_dir() / UPLOADS


def live_results_dir() -> Path:
    """Where the workbench's live runs write their results (`live/` of the data folder)."""
    return data_dir() / "live"


def base_dir_of(path: Path, source: str) -> Path | None:
    """The folder a located preset's relative mesh paths resolve against: its own folder for
    a user preset or a file (None for a shipped preset: it names built-in parts only)."""
    return Path(path).parent if source in ("user", "path") else None


def check_name(name: str) -> str:
    if not isinstance(name, str) or not re.fullmatch(NAME_PATTERN, name):
        raise PresetError(
            f"preset name {name!r} is not allowed: use 1–64 letters, digits, '_' or '-', "
            "starting with a letter or digit (no '/', '..' or paths)"
        )
    return name


def _fmt_loc(loc: tuple) -> str:
    return ".".join(str(p) for p in loc) or "(preset)"


def validation_problems(err: ValidationError) -> list[str]:
    """Pydantic errors as 'field.path: message (got value)' lines."""
    out = []
    for e in err.errors():
        loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = f"unknown field (not part of schema version {SCHEMA_VERSION})"
        got = e.get("input")
        got_s = repr(got) if not isinstance(got, dict) else "{…}"
        if len(got_s) > 60:
            got_s = got_s[:57] + "..."
        out.append(f"{_fmt_loc(loc)}: {msg} (got {got_s})")
    return out


def validate(data: dict[str, Any], *, source: str = "preset") -> Preset:
    """The preset `data` describes. Files of an older schema version are migrated first
    (`task_library.migration`); each change is logged, naming the field."""
    data, notes = migrate(data)
    for note in notes:
        log.warning("%s migrated: %s", source, note)
    try:
        return Preset.model_validate(data)
    except ValidationError as e:
        raise PresetError(f"{source} is invalid:", validation_problems(e)) from None


def parse_toml(text: str, *, source: str = "preset") -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PresetError(f"{source} is not valid TOML: {e}") from None


def read_file(path: Path) -> Preset:
    path = Path(path)
    if not path.is_file():
        raise PresetNotFoundError(f"no preset file at {path}")
    if path.stat().st_size > MAX_PRESET_BYTES:
        raise PresetError(f"{path} is larger than {MAX_PRESET_BYTES} bytes")
    return validate(
        parse_toml(path.read_text(encoding="utf-8"), source=str(path)), source=str(path)
    )


@dataclass(frozen=True)
class PresetEntry:
    name: str
    source: Literal["shipped", "user"]
    path: Path
    description: str


def list_presets() -> list[PresetEntry]:
    out: list[PresetEntry] = []
    for source, folder in (("shipped", SHIPPED_DIR), ("user", user_dir())):
        if not folder.is_dir():
            continue
        for p in sorted(folder.glob("*.toml")):
            try:
                desc = read_file(p).description
            except PresetError as e:
                desc = f"(invalid: {str(e).splitlines()[0]})"
            out.append(PresetEntry(p.stem, source, p, desc))  # type: ignore[arg-type]
    return out


def locate(name_or_path: str) -> tuple[Path, Literal["shipped", "user", "path"]]:
    """A shipped name, a user name, or a path to a .toml file."""
    if name_or_path.endswith(".toml") or os.sep in name_or_path:
        return Path(name_or_path), "path"
    check_name(name_or_path)
    for source, folder in (("shipped", SHIPPED_DIR), ("user", user_dir())):
        p = folder / f"{name_or_path}.toml"
        if p.is_file():
            return p, source  # type: ignore[return-value]
    names = ", ".join(e.name for e in list_presets()) or "(none)"
    raise PresetNotFoundError(f"unknown preset {name_or_path!r}; available: {names}")


def load(name_or_path: str) -> Preset:
    path, _ = locate(name_or_path)
    return read_file(path)


def to_toml(preset: Preset) -> str:
    data = preset.model_dump(mode="json", exclude_none=True)
    return tomli_w.dumps(data)


def save_user_preset(preset: Preset | dict[str, Any], name: str | None = None) -> Path:
    """Validate, then write atomically to the user folder as `<name>.toml`."""
    if isinstance(preset, dict):
        preset = validate(preset)
    name = check_name(name or preset.name)
    if (SHIPPED_DIR / f"{name}.toml").is_file():
        raise PresetReadOnlyError(
            f"{name!r} is a shipped preset and is read-only; save under another name"
        )
    if preset.name != name:
        preset = preset.model_copy(update={"name": name})
    text = to_toml(preset)
    validate(parse_toml(text))  # what we write must read back
    folder = user_dir()
    folder.mkdir(parents=True, exist_ok=True)
    _check_quota(folder, name)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, folder / f"{name}.toml")
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return folder / f"{name}.toml"


def max_user_presets() -> int:
    raw = os.environ.get(MAX_USER_PRESETS_ENV)
    try:
        return int(raw) if raw else DEFAULT_MAX_USER_PRESETS
    except ValueError:
        return DEFAULT_MAX_USER_PRESETS


def _check_quota(folder: Path, name: str) -> None:
    """Replacing a preset is always fine; a new one must fit under the quota."""
    if (folder / f"{name}.toml").is_file():
        return
    limit = max_user_presets()
    count = sum(1 for _ in folder.glob("*.toml"))
    if count >= limit:
        raise PresetError(
            f"the user preset folder holds {count} presets, the limit is {limit} "
            f"(${MAX_USER_PRESETS_ENV}); delete some or replace one"
        )


def delete_user_preset(name: str) -> None:
    check_name(name)
    if (SHIPPED_DIR / f"{name}.toml").is_file():
        raise PresetReadOnlyError(f"{name!r} is a shipped preset and cannot be deleted")
    p = user_dir() / f"{name}.toml"
    if not p.is_file():
        raise PresetNotFoundError(f"no user preset {name!r}")
    p.unlink()
