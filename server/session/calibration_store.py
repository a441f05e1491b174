"""Accepted base calibrations, saved with the cell configuration.

One JSON file in the user's config folder (`json_store`: versioned, written atomically) holds,
per cell, the accepted pose of the part arm's base in the tool arm's base frame; a rejected or
failed calibration never touches the previous one.

A cell is identified by `cell_key`: its scene plus, in simulation, the installation offset of the
part arm (a different offset is a different physical installation, which needs its own
calibration — like a robot that was moved). A real cell would use its installation's name.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from server.session.json_store import STORE_VERSION, config_dir, read_cells, write_cell
from task_library.schema import CellSpec

__all__ = [
    "STORE_VERSION",
    "CalibrationStoreError",
    "StoredCalibration",
    "cell_key",
    "config_dir",
    "load_calibration",
    "save_calibration",
    "store_path",
]

FILE_NAME = "cell_calibration.json"


class CalibrationStoreError(ValueError):
    """The calibration file cannot be read or written; the message names the file."""


@dataclass(frozen=True)
class StoredCalibration:
    cell_key: str
    T_toolbase_partbase: np.ndarray  # (4, 4) part-arm base frame in the tool-arm base frame [m]
    accepted_at: str  # ISO 8601, UTC
    details: dict[str, Any]  # residuals, uncertainty, number of points (for people, not code)


def store_path() -> Path:
    return config_dir() / FILE_NAME


def cell_key(cell: CellSpec) -> str:
    """`duet_cell` for the nominal installation, else the scene plus its offset (compact JSON)."""
    offset = cell.part_arm_base_offset
    if offset == type(offset)():
        return cell.scene
    return f"{cell.scene}+offset{json.dumps(offset.model_dump(mode='json'), separators=(',', ':'))}"


def load_calibration(key: str, path: Path | None = None) -> StoredCalibration | None:
    """The accepted calibration of cell `key`, or None when there is none."""
    path = path or store_path()
    entry = read_cells(path, CalibrationStoreError, "calibration")["cells"].get(key)
    if entry is None:
        return None
    try:
        T = np.array(entry["T_toolbase_partbase"], dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError("T_toolbase_partbase must be a finite 4×4 matrix")
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise ValueError("T_toolbase_partbase does not hold a rotation")
        return StoredCalibration(key, T, str(entry["accepted_at"]), dict(entry.get("details", {})))
    except (KeyError, TypeError, ValueError) as e:
        raise CalibrationStoreError(f"{path}: calibration of {key!r} is invalid ({e})") from None


def save_calibration(
    key: str, T_toolbase_partbase: np.ndarray, details: dict[str, Any], path: Path | None = None
) -> StoredCalibration:
    """Store (replace) the calibration of cell `key`; the other cells' entries are kept."""
    path = path or store_path()
    stored = StoredCalibration(
        key,
        np.array(T_toolbase_partbase, dtype=float),
        datetime.now(UTC).isoformat(timespec="seconds"),
        details,
    )
    entry = {
        "T_toolbase_partbase": stored.T_toolbase_partbase.tolist(),
        "accepted_at": stored.accepted_at,
        "details": details,
    }
    write_cell(path, key, entry, CalibrationStoreError, "calibration")
    return stored
