"""Serving the API with uvicorn: blocking (`duet api`) or on a thread (`duet serve`).

Binding anything but loopback without a token is refused: the API starts runs and writes presets,
so on a network it must not be open to everyone.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import uvicorn

from scenes.errors import DuetError
from server.api.app import DataDirBusyError, Retention, WorkerLimits, create_app
from server.api.options import (
    DEFAULT_QUEUE_SIZE,
    TOKEN_ENV,
    TokenError,
    add_api_arguments,
    default_data_dir,
    resolve_token,
)
from server.api.slow_clients import DeadlineH11Protocol
from server.bind import is_loopback, loopback_hosts

EXIT_INVALID = 2
# Connections (and tasks) served at once; one more gets 503 at once instead of queueing behind
# slow clients. Far above what one operator and a few scripts open.
MAX_CONCURRENCY = 64


class ApiConfigError(DuetError, ValueError):
    pass


@dataclass(frozen=True)
class ApiOptions:
    """How `duet api` / `duet serve` run the API (defaults as the command line's)."""

    workers: int | None = None
    queue_size: int = DEFAULT_QUEUE_SIZE
    limits: WorkerLimits = field(default_factory=WorkerLimits)
    retention: Retention = field(default_factory=Retention)
    log_level: str = "info"


def check_bind(host: str, token: str | None) -> None:
    if not token and not is_loopback(host):
        raise ApiConfigError(
            f"refusing to serve the API on {host} without a token: anyone who can reach it could "
            f"start runs and overwrite presets. Pass --token-file (or set {TOKEN_ENV}), or bind "
            "127.0.0.1."
        )


def _config(
    host: str, port: int, token: str | None, data_dir: Path | str, opts: ApiOptions
) -> uvicorn.Config:
    check_bind(host, token)
    app = create_app(
        data_dir=Path(data_dir),
        token=token or None,
        workers=opts.workers,
        queue_size=opts.queue_size,
        limits=opts.limits,
        retention=opts.retention,
        # Without a token, only this server's own loopback names (DNS rebinding); with one, the
        # token is the door and any name that reaches us may knock.
        allowed_hosts=None if token else loopback_hosts(host, port),
    )
    return uvicorn.Config(
        app,
        host=host.strip("[]"),  # `[::1]` as typed in a URL is `::1` to the socket
        port=port,
        log_level=opts.log_level,
        ws_max_size=64 * 1024,  # stream clients only listen; no reason to accept large frames
        http=DeadlineH11Protocol,
        limit_concurrency=MAX_CONCURRENCY,
        timeout_keep_alive=5,
    )


def run_api(
    host: str,
    port: int,
    token: str | None,
    data_dir: Path | str,
    opts: ApiOptions = ApiOptions(),
) -> None:
    """Serve until interrupted (Ctrl-C / SIGTERM shut down cleanly: active runs end `failed`)."""
    cfg = _config(host, port, token, data_dir, opts)
    ctx = cfg.app.state.ctx
    print(
        f"API: {_url(host, port)}  (docs {_url(host, port)}/docs; {ctx.manager.n_workers} "
        f"worker(s); data in {ctx.data_dir}{'; token required' if token else ''})",
        flush=True,
    )
    uvicorn.Server(cfg).run()


def _url(host: str, port: int) -> str:
    bare = host.strip("[]")
    return f"http://[{bare}]:{port}" if ":" in bare else f"http://{bare}:{port}"


class ApiHandle:
    """A server on a background thread; `stop()` shuts it down and waits for it."""

    def __init__(self, server: uvicorn.Server, thread: threading.Thread, url: str) -> None:
        self.server = server
        self.thread = thread
        self.url = url

    def stop(self, timeout: float = 10.0) -> None:
        self.server.should_exit = True
        self.thread.join(timeout)


def _serve(server: uvicorn.Server) -> None:
    try:
        server.run()
    except SystemExit:  # uvicorn's way to give up when it cannot bind; the starter reports it
        pass


def start_api_background(
    host: str,
    port: int,
    token: str | None,
    data_dir: Path | str | None = None,
    opts: ApiOptions = ApiOptions(log_level="warning"),
    *,
    timeout: float = 10.0,
) -> ApiHandle:
    """Start serving on a daemon thread and return once it accepts connections (`duet serve`).

    `data_dir` None: the same folder as `duet api`, so both list the same runs. Raises
    ApiConfigError (no token off loopback), DataDirBusyError, or OSError (cannot bind)."""
    cfg = _config(host, port, token, data_dir or default_data_dir(), opts)
    server = uvicorn.Server(cfg)
    # uvicorn installs signal handlers only on the main thread; this one is not.
    thread = threading.Thread(target=_serve, args=(server,), name="duet-api", daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            thread.join(timeout)
            # uvicorn exits without the lifespan shutdown when it cannot bind: release the data
            # folder here, or a retry in this process would find it busy.
            cfg.app.state.ctx.close()
            raise OSError(f"the API server did not start on {host}:{port} (port in use?)")
        time.sleep(0.02)
    return ApiHandle(server, thread, _url(host, port))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="duet api", description="the headless HTTP API (FastAPI)")
    return add_api_arguments(p)


def api_main(argv: list[str] | None = None) -> int:
    return run_from_args(build_parser().parse_args(argv))


def options_from_args(args: argparse.Namespace) -> ApiOptions:
    """ApiOptions from `duet api`'s parsed options; ValueError names a bad one."""
    if (args.workers is not None and args.workers < 1) or args.queue_size < 1:
        raise ValueError("--workers and --queue-size must be at least 1")
    if not 0 < args.api_port < 65536:
        raise ValueError(f"--api-port {args.api_port} is not a port (1–65535)")
    if args.run_timeout_s <= 0 or args.worker_memory_mb < 0 or args.keep_runs < 0:
        raise ValueError(
            "--run-timeout-s must be > 0, --worker-memory-mb and --keep-runs must be ≥ 0"
        )
    return ApiOptions(
        workers=args.workers,
        queue_size=args.queue_size,
        limits=WorkerLimits(args.run_timeout_s, args.worker_memory_mb or None),
        retention=Retention(args.keep_runs, args.keep_days or None),
    )


def run_from_args(args: argparse.Namespace) -> int:
    """`duet api` once its options are parsed (see `server.api.options`)."""
    try:
        token = resolve_token(args.token, args.token_file)
        opts = options_from_args(args)
    except (TokenError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INVALID
    data_dir = args.data_dir or default_data_dir()
    try:
        run_api(args.host, args.api_port, token, data_dir, opts)
    except (ApiConfigError, DataDirBusyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INVALID
    return 0
