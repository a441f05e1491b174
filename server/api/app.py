"""The headless HTTP API: presets, scenes, workpieces, and runs in worker processes.

`create_app(data_dir=...)` owns `data_dir`: `runs.sqlite` (run records) and `runs/<id>/`
(metrics.json, telemetry.csv, report.html, written by `run_preset` exactly as `duet run` writes
them). User presets are the task library's user folder (`$DUET_USER_PRESETS`), shared with the
CLI and the workbench. Errors are JSON `{"detail": ..., "problems": [...]}`; a bad preset is a 422
whose problems name the field, the value and what is allowed.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Security
from fastapi.concurrency import run_in_threadpool
from fastapi.security import HTTPBearer

from server.api.context import ApiContext, DataDirBusyError, Retention, WorkerLimits
from server.api.errors import install_error_handlers
from server.api.middleware import OPEN_PATHS, BearerAuth, BodyLimit, HostGuard
from server.api.models import patch_openapi
from server.api.options import DEFAULT_QUEUE_SIZE
from server.api.routes_catalogue import catalogue_router
from server.api.routes_runs import runs_router
from server.api.routes_sweeps import sweeps_router
from server.api.runs import default_workers
from server.sweep.service import SweepService

__all__ = ["DataDirBusyError", "Retention", "WorkerLimits", "create_app"]

MAX_BODY_BYTES = 256 * 1024


def create_app(
    *,
    data_dir: Path | str,
    token: str | None = None,
    workers: int | None = None,
    queue_size: int = DEFAULT_QUEUE_SIZE,
    max_body_bytes: int = MAX_BODY_BYTES,
    limits: WorkerLimits = WorkerLimits(),
    retention: Retention = Retention(),
    allowed_hosts: frozenset[str] | None = None,
) -> FastAPI:
    """`allowed_hosts`: the `Host` values (name:port) a request may carry; None accepts any (a
    token guards the server instead). Serving without a token, `server.api.server` passes the
    loopback names of the bound port, so a page on another site cannot reach the API through a
    name that resolves to 127.0.0.1 (DNS rebinding)."""
    ctx = ApiContext(
        Path(data_dir),
        workers=workers or default_workers(),
        queue_size=queue_size,
        limits=limits,
        retention=retention,
    )
    sweeps = SweepService(  # the runs' memory limit holds for sweep workers too (Dask's nanny)
        Path(data_dir) / "sweeps", workers=workers or default_workers(), memory_mb=limits.memory_mb
    )

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield
        await run_in_threadpool(sweeps.close)
        await run_in_threadpool(ctx.close)

    # The token is enforced by BearerAuth; this only documents it in the OpenAPI schema.
    secured = [Security(HTTPBearer(auto_error=False))] if token else []
    app = FastAPI(
        title="Duet API",
        version="1",
        summary="Presets, scenes and headless runs of the Duet two-arm force-control workbench",
        lifespan=lifespan,
        dependencies=secured,
        separate_input_output_schemas=False,
    )
    app.state.ctx = ctx
    plain_openapi = app.openapi

    # Answers the middleware gives before any route runs, documented on every operation they
    # can reach (a client and the schema fuzzer see every status the server really sends).
    door = {"413": "request body too large"}
    if token:
        door["401"] = "missing or wrong bearer token"
    if allowed_hosts is not None:
        door["403"] = "the Host (or websocket Origin) is not this server's"

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = patch_openapi(plain_openapi())
            for name in ("HTTPValidationError", "ValidationError"):
                doc["components"]["schemas"].pop(name, None)
            problem_ref = {"$ref": "#/components/schemas/Problem"}
            for path, ops in doc["paths"].items():
                for op in ops.values():
                    for code, why in door.items():
                        if code == "401" and path in OPEN_PATHS:
                            continue
                        op["responses"].setdefault(
                            code,
                            {
                                "description": why,
                                "content": {"application/json": {"schema": problem_ref}},
                            },
                        )
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    app.add_middleware(BodyLimit, max_bytes=max_body_bytes)
    if token:
        app.add_middleware(BearerAuth, token=token)  # nothing runs unauthorised
    if allowed_hosts is not None:
        app.add_middleware(HostGuard, allowed=allowed_hosts)  # outermost: wrong Host, no answer

    install_error_handlers(app)
    app.include_router(catalogue_router(ctx))
    app.include_router(runs_router(ctx))
    app.include_router(sweeps_router(sweeps))
    return app
