"""`.ci/ensure-chromium`, the set-up step of `make test` and CI: its decision (present / root /
sudo / none) on a machine it cannot change. `id` and `sudo` are stand-ins on PATH, and the browser
path is a temporary file, so nothing is installed or uninstalled."""

from __future__ import annotations

import os
import stat
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / ".ci" / "ensure-chromium"


def _exe(path: Path, body: str) -> Path:
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


def _run(tmp_path: Path, *, present: bool, uid: int, sudo_ok: bool | None, dry: bool = True):
    shims = tmp_path / "bin"
    shims.mkdir(exist_ok=True)
    _exe(shims / "id", f'[ "$1" = "-u" ] && echo {uid} || exec /usr/bin/id "$@"')
    if sudo_ok is not None:
        # the stand-in refuses to run anything but `sudo -n true`: a wrong decision cannot install
        _exe(shims / "sudo", f'[ "$*" = "-n true" ] && exit {0 if sudo_ok else 1}; exit 97')
    browser = tmp_path / "chromium"
    if present:
        _exe(browser, "echo Chromium 1.0")
    env = {
        **os.environ,
        "PATH": f"{shims}:/usr/bin:/bin",
        "DUET_CHROMIUM": str(browser),
    }
    if sudo_ok is None:
        # no sudo at all: a PATH of the stand-ins and a copy of the few tools the script needs
        env["PATH"] = str(shims)
        for tool in ("bash", "sh"):
            (shims / tool).symlink_to(Path("/bin") / tool)
    args = [str(shims / "bash") if sudo_ok is None else "bash", str(SCRIPT)] + (
        ["--dry-run"] if dry else []
    )
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize(
    ("present", "uid", "sudo_ok", "expected"),
    [
        (True, 1000, False, "present"),
        (True, 0, True, "present"),  # present wins: never a second install
        (False, 0, False, "root"),
        (False, 1000, True, "sudo"),
        (False, 1000, False, "none"),
        (False, 1000, None, "none"),  # no sudo on the machine
    ],
)
def test_decision(tmp_path, present, uid, sudo_ok, expected):
    proc = _run(tmp_path, present=present, uid=uid, sudo_ok=sudo_ok)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == expected


def test_present_does_nothing(tmp_path):
    proc = _run(tmp_path, present=True, uid=1000, sudo_ok=False, dry=False)
    assert proc.returncode == 0
    assert proc.stdout == "" and proc.stderr == ""


def test_none_stops_with_one_line_naming_the_command(tmp_path):
    proc = _run(tmp_path, present=False, uid=1000, sudo_ok=False, dry=False)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "apt-get install -y chromium" in lines[0] and "chromium" in lines[0]
    assert proc.stdout == ""


def test_make_test_and_ci_share_the_one_script():
    makefile = (REPO / "Makefile").read_text()
    ci = (REPO / ".ci" / "run").read_text()
    assert ".ci/ensure-chromium" in makefile
    assert "apt-get" not in ci, ".ci/run must not carry a second copy of the install logic"
    assert "make test" in ci
