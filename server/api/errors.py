"""Errors as JSON `{"detail": ..., "problems": [...]}` with the right status.

A bad preset or request is a 422 whose problems say 'field.path: message (got value)', in the
task library's words; unknown names 404; shipped presets 403; a full queue 429 + Retry-After.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from server.api.context import Conflict, NotFound
from server.api.models import Problem
from server.api.runs import QueueFullError, ShuttingDownError
from task_library.storage import PresetError, PresetNotFoundError, PresetReadOnlyError

RETRY_AFTER_S = 2
E404 = {404: {"model": Problem}}
E422 = {422: {"model": Problem}}


def problem(status: int, detail: str, problems: list[str] | None = None, **kw: Any) -> JSONResponse:
    return JSONResponse(Problem(detail=detail, problems=problems or []).model_dump(), status, **kw)


def _short_repr(value: Any) -> str:
    try:
        s = repr(value) if not isinstance(value, dict) else "{…}"
    except RecursionError:
        s = "(deeply nested)"
    return s if len(s) <= 60 else s[:57] + "..."


def request_problems(exc: RequestValidationError) -> list[str]:
    """FastAPI's own validation errors in the task library's 'field: message (got value)' form."""
    out = []
    for e in exc.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(request)"
        out.append(f"{loc}: {e['msg']} (got {_short_repr(e.get('input'))})")
    return out


# FastAPI's 400 for a body it could not decode (invalid UTF-8, nesting past the recursion limit,
# an integer over Python's 4300-digit limit): ours is the documented 422 with `problems`.
_FASTAPI_BODY_ERROR = "There was an error parsing the body"


def _body_problem(cause: BaseException | None) -> str:
    if isinstance(cause, UnicodeDecodeError):
        return "body: not UTF-8 text (JSON must be UTF-8)"
    if isinstance(cause, RecursionError):
        return "body: nested too deeply to read"
    if isinstance(cause, ValueError) and "digits" in str(cause):
        return "body: an integer has too many digits (at most 4300)"
    return "body: not valid JSON"


def allowed_methods(app: Any, scope: dict[str, Any]) -> list[str]:
    """Every method some route serves at this path (Starlette's own 405 names only the first
    route's, and GET /runs and POST /runs are two routes)."""
    probe = {**scope, "method": "GET", "type": "http"}
    methods: set[str] = set()

    def walk(routes: Any) -> None:
        for route in routes:
            inner = getattr(route, "original_router", None)  # an included router (FastAPI)
            if inner is not None:
                walk(inner.routes)
            elif getattr(route, "methods", None) and route.matches(probe)[0] != Match.NONE:
                methods.update(route.methods)

    walk(app.router.routes)
    return sorted(methods)


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, e: StarletteHTTPException) -> JSONResponse:
        if e.status_code == 400 and e.detail == _FASTAPI_BODY_ERROR:
            return problem(422, "the request body is not valid JSON", [_body_problem(e.__cause__)])
        if e.status_code == 405:
            methods = allowed_methods(request.app, dict(request.scope))
            return problem(
                405,
                f"method {request.method} is not allowed here; allowed: {', '.join(methods)}",
                headers={"Allow": ", ".join(methods)},
            )
        return problem(e.status_code, str(e.detail), headers=getattr(e, "headers", None))

    @app.exception_handler(PresetError)
    async def _preset_error(_: Request, e: PresetError) -> JSONResponse:
        status = 404 if isinstance(e, PresetNotFoundError) else 422
        status = 403 if isinstance(e, PresetReadOnlyError) else status
        return problem(status, str(e).split("\n")[0], e.problems)

    @app.exception_handler(RequestValidationError)
    async def _request_error(_: Request, e: RequestValidationError) -> JSONResponse:
        return problem(422, "the request is invalid", request_problems(e))

    @app.exception_handler(QueueFullError)
    async def _queue_full(_: Request, e: QueueFullError) -> JSONResponse:
        # 429, not 503: a full queue is the client's cue to back off, not a server fault (and
        # the schema fuzzer rightly counts every 5xx as one).
        status = 503 if isinstance(e, ShuttingDownError) else 429
        return problem(status, str(e), headers={"Retry-After": str(RETRY_AFTER_S)})

    @app.exception_handler(NotFound)
    async def _not_found(_: Request, e: NotFound) -> JSONResponse:
        return problem(404, str(e))

    @app.exception_handler(Conflict)
    async def _conflict(_: Request, e: Conflict) -> JSONResponse:
        return problem(409, str(e))
