"""`duet api` command-line options and defaults.

Kept free of FastAPI and uvicorn so that `duet` can build its parser without loading them: the
server itself is imported only when `duet api` runs.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from scenes.errors import DuetError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
DEFAULT_QUEUE_SIZE = 32  # runs waiting for a worker; one more gets 429 + Retry-After
# Per run, as the run manager applies them (kept here, free of the server's imports).
DEFAULT_RUN_WALL_CLOCK_S = 900.0
DEFAULT_WORKER_MEMORY_MB = 4096
DEFAULT_KEEP_RUNS = 1000
DEFAULT_KEEP_DAYS = 30.0
TOKEN_ENV = "DUET_API_TOKEN"
MIN_TOKEN_CHARS = 16  # a guessable token is no door: ≥ 16 characters (e.g. `openssl rand -hex 16`)
DATA_DIR_ENV = "DUET_API_DATA"


class TokenError(DuetError, ValueError):
    """The token given is unusable (too short, unreadable file, two sources)."""


def resolve_token(
    cli_token: str | None, token_file: Path | None, *, warn: bool = True
) -> str | None:
    """The token from `--token-file`, `--token` or $DUET_API_TOKEN, in that order of preference;
    None when none is given. `--token` works but is visible to every user in `ps`: a warning says
    so. Raises TokenError for a token shorter than MIN_TOKEN_CHARS or an unreadable file."""
    import sys

    if cli_token and token_file:
        raise TokenError("give either --token or --token-file, not both")
    if token_file is not None:
        try:
            token = Path(token_file).read_text(encoding="utf-8").strip()
        except OSError as e:
            raise TokenError(f"--token-file {token_file}: {e.strerror or e}") from None
        source = f"--token-file {token_file}"
    elif cli_token:
        token, source = cli_token, "--token"
        if warn:
            print(
                f"warning: --token is visible to every user of this machine (ps); prefer "
                f"--token-file or ${TOKEN_ENV}",
                file=sys.stderr,
            )
    else:
        token, source = os.environ.get(TOKEN_ENV) or None, f"${TOKEN_ENV}"
    if token is not None and len(token) < MIN_TOKEN_CHARS:
        raise TokenError(
            f"{source}: the token has {len(token)} characters; at least {MIN_TOKEN_CHARS} are "
            "needed (e.g. `openssl rand -hex 16`)"
        )
    return token


def default_data_dir() -> Path:
    return Path(os.environ.get(DATA_DIR_ENV, Path.home() / ".local/share/duet/api"))


def add_token_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--token",
        default=None,
        help=f"bearer token every route but /health requires (default ${TOKEN_ENV}); needed to "
        f"bind anything but loopback; at least {MIN_TOKEN_CHARS} characters. Visible in `ps`: "
        "prefer --token-file",
    )
    p.add_argument(
        "--token-file", type=Path, default=None, help="read the token from this file instead"
    )


def add_api_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to bind (default {DEFAULT_HOST})")
    p.add_argument(
        "--api-port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT})"
    )
    add_token_arguments(p)
    p.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help=f"run records and results (default ${DATA_DIR_ENV} or ~/.local/share/duet/api)",
    )
    p.add_argument("--workers", type=int, default=None, help="worker processes (default cores−1)")
    p.add_argument(
        "--queue-size",
        type=int,
        default=DEFAULT_QUEUE_SIZE,
        help=f"runs that may wait for a worker (default {DEFAULT_QUEUE_SIZE})",
    )
    p.add_argument(
        "--run-timeout-s",
        type=float,
        default=DEFAULT_RUN_WALL_CLOCK_S,
        help=f"wall-clock limit of one run (default {DEFAULT_RUN_WALL_CLOCK_S:g} s)",
    )
    p.add_argument(
        "--worker-memory-mb",
        type=int,
        default=DEFAULT_WORKER_MEMORY_MB,
        help=f"address space a worker process may add for its runs, beyond its own code and "
        f"libraries (default {DEFAULT_WORKER_MEMORY_MB} MB; 0: no limit)",
    )
    p.add_argument(
        "--keep-runs",
        type=int,
        default=DEFAULT_KEEP_RUNS,
        help=f"finished runs kept, newest first (default {DEFAULT_KEEP_RUNS})",
    )
    p.add_argument(
        "--keep-days",
        type=float,
        default=DEFAULT_KEEP_DAYS,
        help=f"finished runs older than this are deleted (default {DEFAULT_KEEP_DAYS:g}; 0: no "
        "age limit)",
    )
    return p
