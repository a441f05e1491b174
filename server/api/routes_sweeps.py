"""Routes of sweeps: `POST /sweeps` starts one, `GET /sweeps/ID` its progress, table and report.

A sweep request is a run request (the same preset / spec / overrides, checked by the same
`prepare_run`, so every bound of `POST /runs` holds) plus `vary`, `samples` and `seed` as
`duet sweep` takes them; every variant is checked as a run request of its own before anything
is queued, and the variant count is bounded (MAX_API_VARIANTS).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel, Field, ValidationError

from server.api.context import Conflict, NotFound
from server.api.errors import E404, E422, RETRY_AFTER_S, problem
from server.api.models import MAX_OVERRIDE_CHARS, Problem, RunRequest
from server.api.run_requests import check_workpiece, prepare_run
from server.api.worker import json_safe
from server.sweep.objective import DEFAULT_METRIC, Objective
from server.sweep.plan import make_plan
from server.sweep.service import SweepQueueFullError, SweepService, SweepView
from server.sweep.spec import SweepError, parse_axes
from task_library.storage import PresetError

MAX_API_VARIANTS = 64
MAX_VARY = 8


class SweepRequest(RunRequest):
    """A run request — exactly one of `preset` or `spec`, and `overrides` applied to every
    variant, with every check of `POST /runs` — and what to vary."""

    vary: list[Annotated[str, Field(max_length=MAX_OVERRIDE_CHARS)]] = Field(
        min_length=1,
        max_length=MAX_VARY,
        description="`duet sweep --vary` KEY=SPEC: 'a,b,c', 'LOW:HIGH:COUNT', 'normal:M:S', "
        "'uniform:LOW:HIGH'",
        examples=[["cell.friction=0.05,0.3"]],
    )
    samples: int | None = Field(default=None, ge=1, le=MAX_API_VARIANTS)
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    objective: str = Field(default=DEFAULT_METRIC, max_length=64)


class SweepAccepted(BaseModel):
    id: str
    status: str
    variants: int
    url: str


class SweepDetail(BaseModel):
    id: str
    preset: str
    status: str
    finished: int
    total: int
    progress: float = Field(ge=0, le=1)
    outcomes: dict[str, int]
    rows: list[dict[str, Any]] = Field(description="one per finished variant: params, metrics")
    error: str | None
    table_url: str | None
    report_url: str | None

    @classmethod
    def of(cls, v: SweepView) -> SweepDetail:
        done = v.status == "done"
        return cls(
            id=v.id,
            preset=v.preset,
            status=v.status,
            finished=v.finished,
            total=v.total,
            progress=v.progress,
            outcomes=v.outcomes,
            rows=[json_safe(r) for r in v.rows],
            error=v.error,
            table_url=f"/sweeps/{v.id}/table" if done else None,
            report_url=f"/sweeps/{v.id}/report" if done else None,
        )


def check_sweep(req: SweepRequest, *, max_variants: int = MAX_API_VARIANTS):
    """The plan of a sweep request, each variant checked as `POST /runs` checks a run."""
    preset, _, _ = prepare_run(req)
    base_dir = check_workpiece(preset)
    base = prepare_run(req.model_copy(update={"overrides": []}))[0]
    try:
        plan = make_plan(
            req.preset or preset.name,
            parse_axes(req.vary, option="vary"),
            base_sets=req.overrides,
            samples=req.samples,
            seed=req.seed,
            max_variants=max_variants,
            preset=base,
            base_dir=base_dir,
        )
        objective = Objective.of(req.objective)
    except SweepError:
        raise
    for v in plan.variants:  # whatever bounds the runs route enforces, each variant meets them
        try:
            run = RunRequest(preset=req.preset, spec=req.spec, overrides=list(v.sets))
        except ValidationError as e:
            raise PresetError(f"vary: variant {v.index} is not a valid run request",
                              [f"{'.'.join(map(str, x['loc']))}: {x['msg']}" for x in e.errors()]) from None  # fmt: skip
        check_workpiece(prepare_run(run)[0])
    return plan, objective


def sweeps_router(service: SweepService) -> APIRouter:
    router = APIRouter()

    def get(sweep_id: str) -> SweepView:
        v = service.view(sweep_id)
        if v is None:
            raise NotFound(f"no sweep {sweep_id!r}")
        return v

    @router.post(
        "/sweeps",
        status_code=202,
        response_model=SweepAccepted,
        tags=["sweeps"],
        responses={429: {"model": Problem}, **E404, **E422},
    )
    def submit_sweep(req: SweepRequest) -> JSONResponse:
        """Queue a robustness sweep: every variant a headless run, as `duet sweep`."""
        try:
            plan, objective = check_sweep(req)
        except SweepError as e:  # the option names of the CLI are the request's fields here
            raise PresetError(str(e).split("\n")[0].replace("--vary", "vary"), e.problems) from None
        try:
            sweep_id = service.submit(plan, objective)
        except SweepQueueFullError as e:
            return problem(429, str(e), headers={"Retry-After": str(RETRY_AFTER_S)})
        body = SweepAccepted(id=sweep_id, status="queued", variants=len(plan.variants),
                             url=f"/sweeps/{sweep_id}")  # fmt: skip
        return JSONResponse(body.model_dump(), 202, headers={"Location": body.url})

    @router.get("/sweeps/{sweep_id}", response_model=SweepDetail, tags=["sweeps"], responses=E404)
    def sweep_detail(sweep_id: str) -> SweepDetail:
        return SweepDetail.of(get(sweep_id))

    def _file(v: SweepView, path: Path | None, what: str) -> Path:
        if path is None:
            raise Conflict(f"sweep {v.id} is {v.status}; its {what} exists once it is done")
        return path

    @router.get(
        "/sweeps/{sweep_id}/table",
        tags=["sweeps"],
        response_class=FileResponse,
        responses={200: {"content": {"text/csv": {}}}, 409: {"model": Problem}, **E404},
    )
    def sweep_table(sweep_id: str) -> FileResponse:
        v = get(sweep_id)
        return FileResponse(_file(v, v.table, "table"), media_type="text/csv",
                            filename=f"sweep_{sweep_id}.csv")  # fmt: skip

    @router.get(
        "/sweeps/{sweep_id}/report",
        tags=["sweeps"],
        response_class=FileResponse,
        responses={200: {"content": {"text/html": {}}}, 409: {"model": Problem}, **E404},
    )
    def sweep_report(sweep_id: str) -> FileResponse:
        v = get(sweep_id)
        return FileResponse(_file(v, v.report, "report"), media_type="text/html")

    return router
