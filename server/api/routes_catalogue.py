"""Routes that describe what exists: /health, /scenes, /workpieces, /presets (read and write)."""

from __future__ import annotations

import inspect
import json
import typing
from typing import Annotated

from fastapi import APIRouter, Request
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from scenes.workpieces import WORKPIECES
from server.api.context import ApiContext
from server.api.errors import E404, E422
from server.api.models import (
    PRESET_REF,
    Health,
    PresetInfo,
    PresetSaved,
    Problem,
    SceneInfo,
    WorkpieceInfo,
)
from server.api.preset_cache import PresetListCache
from server.api.run_requests import check_workpiece
from server.api.worker import json_safe
from task_library.schema import NAME_PATTERN, CellSpec, Preset
from task_library.storage import (
    SHIPPED_DIR,
    PresetError,
    PresetReadOnlyError,
    check_name,
    delete_user_preset,
    load,
    save_user_preset,
    user_dir,
    validate,
)

SCENES = {"duet_cell": "two 6R arms (tool_arm, part_arm), table with fixture"}
# The pattern is documented, not enforced here: `check_name` rejects bad names with the task
# library's message (and the fuzzer still tries names outside it).
PresetName = Annotated[str, PathParam(json_schema_extra={"pattern": NAME_PATTERN})]


def catalogue_router(ctx: ApiContext) -> APIRouter:
    router = APIRouter()
    preset_list = PresetListCache()

    @router.get("/health", response_model=Health, tags=["meta"])
    def health() -> Health:
        return Health(**ctx.manager.stats())

    @router.get("/scenes", response_model=list[SceneInfo], tags=["catalogue"])
    def scenes() -> list[SceneInfo]:
        holders = list(typing.get_args(CellSpec.model_fields["holder"].annotation))
        tools = list(typing.get_args(CellSpec.model_fields["tool"].annotation))
        return [
            SceneInfo(name=n, description=d, holders=holders, tools=tools)
            for n, d in SCENES.items()
        ]

    @router.get("/workpieces", response_model=list[WorkpieceInfo], tags=["catalogue"])
    def workpieces() -> list[WorkpieceInfo]:
        out = []
        for name, fn in WORKPIECES.items():
            params = {
                p.name: json_safe(p.default)
                for p in inspect.signature(fn).parameters.values()
                if p.default is not inspect.Parameter.empty
            }
            doc = (fn.__doc__ or "").strip().split("\n")[0]
            out.append(WorkpieceInfo(name=name, description=doc, params=params))
        return out

    @router.get("/presets", response_model=list[PresetInfo], tags=["presets"])
    def presets() -> list[PresetInfo]:
        return [
            PresetInfo(name=e.name, source=e.source, description=e.description)
            for e in preset_list.entries()
        ]

    @router.get(
        "/presets/{name}", tags=["presets"], responses={200: {"model": Preset}, **E404, **E422}
    )
    def get_preset(name: PresetName) -> JSONResponse:
        check_name(name)  # before `load`: it would take 'x.toml' for a path
        return JSONResponse(load(name).model_dump(mode="json", exclude_none=True))

    @router.put(
        "/presets/{name}",
        tags=["presets"],
        response_model=PresetSaved,
        responses={201: {"model": PresetSaved}, 403: {"model": Problem}, **E422},
        openapi_extra={
            "requestBody": {
                "required": True,
                "content": {"application/json": {"schema": PRESET_REF}},
            }
        },
    )
    async def put_preset(name: PresetName, request: Request) -> JSONResponse:
        """Create or replace a user preset; the name in the path wins over the body's `name`."""
        check_name(name)
        raw = await request.body()
        try:
            body = json.loads(raw)
        except (ValueError, RecursionError):
            raise PresetError("the body is not valid JSON (expected a preset object)") from None
        if not isinstance(body, dict):
            raise PresetError(f"the body must be a preset object (got {type(body).__name__})")
        if isinstance(body.get("name"), str) and body.get("name") != name:
            body = {**body, "name": name}  # a copy saved under a new name need not be edited

        def save() -> bool:
            existed = (user_dir() / f"{name}.toml").is_file()
            preset = validate(body, source="preset")
            check_workpiece(preset)  # what POST /runs would refuse is not stored either
            save_user_preset(preset, name)
            preset_list.invalidate()
            return not existed

        created = await run_in_threadpool(save)
        saved = PresetSaved(name=name, created=created)
        return JSONResponse(saved.model_dump(), 201 if created else 200)

    @router.delete(
        "/presets/{name}",
        status_code=204,
        tags=["presets"],
        responses={403: {"model": Problem}, **E404, **E422},
    )
    def delete_preset(name: PresetName) -> Response:
        if (SHIPPED_DIR / f"{check_name(name)}.toml").is_file():
            raise PresetReadOnlyError(f"{name!r} is a shipped preset and cannot be deleted")
        delete_user_preset(name)
        preset_list.invalidate()
        return Response(status_code=204)

    return router
