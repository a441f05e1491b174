"""Routes of runs: submit, list, status, results, cancel, and the live stream."""

from __future__ import annotations

import asyncio
import contextlib
import secrets
from typing import Annotated, Any

from fastapi import APIRouter, Body, Query, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse

from server.api.context import ApiContext, Conflict
from server.api.errors import E404, E422
from server.api.models import (
    RUN_REQUEST_EXAMPLES,
    Problem,
    RunAccepted,
    RunDetail,
    RunPage,
    RunRequest,
    RunSummary,
)
from server.api.run_requests import check_workpiece, prepare_run
from server.api.store import TERMINAL, RunRecord, Status
from server.api.worker import json_safe

STREAM_HZ = 10.0


def run_detail(ctx: ApiContext, r: RunRecord) -> RunDetail:
    done = r.status == "done"
    return RunDetail(
        **RunSummary.of(r).model_dump(),
        metrics=json_safe(r.metrics),
        live=ctx.manager.live(r.id) if r.status == "running" else None,
        spec=r.spec,
        telemetry_url=f"/runs/{r.id}/telemetry" if done else None,
        report_url=f"/runs/{r.id}/report" if done else None,
    )


def runs_router(ctx: ApiContext) -> APIRouter:
    router = APIRouter()

    @router.post(
        "/runs",
        status_code=202,
        response_model=RunAccepted,
        tags=["runs"],
        responses={
            429: {"model": Problem, "description": "run queue full; retry after Retry-After"},
            503: {"model": Problem, "description": "shutting down; retry after Retry-After"},
            **E404,
            **E422,
        },
    )
    def submit_run(
        req: Annotated[RunRequest, Body(openapi_examples=RUN_REQUEST_EXAMPLES)],
    ) -> JSONResponse:
        """Queue a run of a stored preset or of a preset object, with optional overrides."""
        preset, source, spec = prepare_run(req)
        base_dir = check_workpiece(preset)
        run_id = secrets.token_hex(8)
        ctx.manager.submit(
            run_id,
            preset=preset.name,
            source=source,
            spec=spec,
            overrides=list(req.overrides),
            base_dir=base_dir,
        )
        ctx.prune(force=False)
        body = RunAccepted(id=run_id, status="queued", url=f"/runs/{run_id}")
        return JSONResponse(body.model_dump(), 202, headers={"Location": body.url})

    @router.get("/runs", response_model=RunPage, tags=["runs"])
    def list_runs(
        offset: Annotated[int, Query(ge=0, le=1_000_000_000)] = 0,
        limit: Annotated[int, Query(ge=1, le=500)] = 50,
        status: Annotated[Status | None, Query(description="only runs in this state")] = None,
    ) -> RunPage:
        """Newest first; `total` counts the runs that match."""
        total, rows = ctx.store.page(offset, limit, status=status)
        return RunPage(
            total=total, offset=offset, limit=limit, items=[RunSummary.of(r) for r in rows]
        )

    @router.get("/runs/{run_id}", response_model=RunDetail, tags=["runs"], responses=E404)
    def get_run_detail(run_id: str) -> RunDetail:
        return run_detail(ctx, ctx.get_run(run_id))

    @router.get(
        "/runs/{run_id}/telemetry",
        tags=["runs"],
        response_class=FileResponse,
        responses={200: {"content": {"text/csv": {}}}, 409: {"model": Problem}, **E404},
    )
    def telemetry(run_id: str) -> FileResponse:
        path = ctx.run_file(ctx.get_run(run_id), "telemetry.csv")
        return FileResponse(path, media_type="text/csv", filename=f"{run_id}_telemetry.csv")

    @router.get(
        "/runs/{run_id}/report",
        tags=["runs"],
        response_class=FileResponse,
        responses={200: {"content": {"text/html": {}}}, 409: {"model": Problem}, **E404},
    )
    def report(run_id: str) -> FileResponse:
        return FileResponse(
            ctx.run_file(ctx.get_run(run_id), "report.html"), media_type="text/html"
        )

    @router.delete(
        "/runs/{run_id}",
        response_model=RunDetail,
        tags=["runs"],
        responses={409: {"model": Problem}, **E404},
    )
    def cancel_run(run_id: str) -> RunDetail:
        """Cancel a queued run, or stop a running one by terminating its worker process."""
        r = ctx.get_run(run_id)
        if r.status in TERMINAL or not ctx.manager.cancel(run_id):
            raise Conflict(f"run {run_id} is {ctx.get_run(run_id).status}; only active runs cancel")
        return run_detail(ctx, ctx.get_run(run_id))

    @router.websocket("/runs/{run_id}/stream")
    async def stream(ws: WebSocket, run_id: str) -> None:
        """Progress and a telemetry summary at ≤ 10 Hz while the run is active; the last message
        carries the final status, then the server closes (1000). Unknown id: close 4404."""
        await ws.accept()
        r = await run_in_threadpool(ctx.store.get, run_id)
        if r is None:
            await ws.send_json({"error": f"no run {run_id!r}"})
            await ws.close(code=4404)
            return
        gone = asyncio.Event()

        async def watch_client() -> None:  # the only way to learn that the client left
            try:
                while True:
                    if (await ws.receive())["type"] == "websocket.disconnect":
                        break
            except (WebSocketDisconnect, RuntimeError):
                pass
            gone.set()

        watcher = asyncio.create_task(watch_client())
        last: dict[str, Any] | None = None
        try:
            while not gone.is_set():
                r = await run_in_threadpool(ctx.store.get, run_id)
                if r is None:  # removed by the retention rule while we watched
                    await ws.send_json({"error": f"run {run_id!r} was removed"})
                    await ws.close(code=4404)
                    return
                msg = {
                    "id": r.id,
                    "status": r.status,
                    "progress": r.progress,
                    "live": ctx.manager.live(run_id) if r.status == "running" else None,
                }
                if r.status in TERMINAL:
                    msg.update(outcome=r.outcome, error=r.error)
                if msg != last:
                    await ws.send_json(json_safe(msg))
                    last = msg
                if r.status in TERMINAL:
                    await ws.close(code=1000)
                    return
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(gone.wait(), timeout=1.0 / STREAM_HZ)
        except (WebSocketDisconnect, RuntimeError):
            pass  # the client went away mid-send
        finally:
            watcher.cancel()

    return router
