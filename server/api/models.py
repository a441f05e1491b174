"""Request and response bodies of the HTTP API (they are also its OpenAPI schema)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema, model_validator

from server.api.store import RunRecord, Status

PRESET_REF = {"$ref": "#/components/schemas/Preset"}
# pydantic cannot emit a $ref to a schema it does not generate itself; this marker is swapped for
# PRESET_REF when the app builds its OpenAPI document (`app.preset_refs`).
PRESET_MARKER = "x-duet-preset"
MAX_OVERRIDES = 100
MAX_OVERRIDE_CHARS = 1000

# Kept as the raw JSON object (validated by task_library like every other preset input, with the
# same error messages); documented as a Preset so that clients and fuzzers see the real schema.
PresetJSON = Annotated[dict[str, Any], WithJsonSchema({"type": "object", PRESET_MARKER: True})]


_FASTAPI_422 = "#/components/schemas/HTTPValidationError"


def patch_openapi(node: Any) -> Any:
    """PRESET_MARKER schemas → PRESET_REF; FastAPI's default 422 body → ours (`Problem`, which
    the app's handler for request validation errors really returns)."""
    if isinstance(node, dict):
        if node.get(PRESET_MARKER):
            return dict(PRESET_REF)
        if node.get("$ref") == _FASTAPI_422:
            return {"$ref": "#/components/schemas/Problem"}
        return {k: patch_openapi(v) for k, v in node.items()}
    if isinstance(node, list):
        return [patch_openapi(v) for v in node]
    return node


class Problem(BaseModel):
    detail: str
    problems: list[str] = Field(
        default_factory=list,
        description="one line per bad field: 'field.path: message (got value)'",
    )


# `preset` / `spec` of a request that takes exactly one of them (runs, sweeps). The schema says
# "exactly one" itself (EXACTLY_ONE), so a client or a fuzzer reading it knows that `{}` and
# `{preset, spec}` are refused; absent and null are one thing to the server, so the schema offers
# neither field as nullable.
PresetNameField = Annotated[
    str | None, WithJsonSchema({"type": "string", "maxLength": 64, "minLength": 1})
]
PresetSpecField = Annotated[
    PresetJSON | None, WithJsonSchema({"type": "object", PRESET_MARKER: True})
]
EXACTLY_ONE: dict[str, Any] = {"oneOf": [{"required": ["preset"]}, {"required": ["spec"]}]}


def check_exactly_one(preset: str | None, spec: dict[str, Any] | None) -> None:
    if (preset is None) == (spec is None):
        raise ValueError("give exactly one of 'preset' (a stored preset's name) or 'spec'")


class RunRequest(BaseModel):
    """Exactly one of `preset` (a stored preset's name) or `spec` (a whole preset)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=EXACTLY_ONE)

    preset: PresetNameField = Field(default=None, max_length=64, examples=["disc_single"])
    spec: PresetSpecField = None
    overrides: list[Annotated[str, Field(max_length=MAX_OVERRIDE_CHARS)]] = Field(
        default_factory=list,
        max_length=MAX_OVERRIDES,
        description="`duet run --set` assignments, applied in order: 'moves.track.max_duration_s=1'",
        examples=[["moves.track.max_duration_s=1.0"]],
    )

    @model_validator(mode="after")
    def _exactly_one(self) -> RunRequest:
        check_exactly_one(self.preset, self.spec)
        return self


# A short real run, as the documented example of `POST /runs`: schema-driven fuzzers replay it
# first, so they also reach the accepted path (202, or 429 once the queue is full).
RUN_REQUEST_EXAMPLES = {
    "short_run": {
        "summary": "disc_single, cut short",
        "value": {"preset": "disc_single", "overrides": ["moves.*.max_duration_s=1.0"]},
    }
}


class RunAccepted(BaseModel):
    id: str
    status: Status
    url: str


def _iso(t: float | None) -> str | None:
    return None if t is None else datetime.fromtimestamp(t, UTC).isoformat()


class RunSummary(BaseModel):
    id: str
    preset: str
    source: Literal["preset", "spec"]
    overrides: list[str]
    status: Status
    progress: float = Field(ge=0, le=1)
    outcome: str | None = Field(description="the run's outcome (completed, timeout, …) when done")
    error: str | None
    created_at: str
    started_at: str | None
    finished_at: str | None

    @classmethod
    def of(cls, r: RunRecord) -> RunSummary:
        return cls(
            id=r.id,
            preset=r.preset,
            source=r.source,
            overrides=r.overrides,
            status=r.status,
            progress=r.progress,
            outcome=r.outcome,
            error=r.error,
            created_at=_iso(r.created_at) or "",
            started_at=_iso(r.started_at),
            finished_at=_iso(r.finished_at),
        )


class RunDetail(RunSummary):
    metrics: dict[str, Any] | None = Field(description="metrics.json, when done")
    live: dict[str, Any] | None = Field(
        default=None, description="while running: sim time, move, contact force"
    )
    spec: PresetJSON = Field(description="the preset as submitted, before overrides")
    telemetry_url: str | None = None
    report_url: str | None = None


class RunPage(BaseModel):
    total: int
    offset: int
    limit: int
    items: list[RunSummary]


class PresetInfo(BaseModel):
    name: str
    source: Literal["shipped", "user"]
    description: str


class PresetSaved(BaseModel):
    name: str
    source: Literal["user"] = "user"
    created: bool


class WorkpieceInfo(BaseModel):
    name: str
    description: str
    params: dict[str, Any] = Field(description="parameters (`cell.workpiece_params`) and defaults")


class SceneInfo(BaseModel):
    name: str
    description: str
    holders: list[str]
    tools: list[str]


class Health(BaseModel):
    status: Literal["ok"] = "ok"
    workers: int
    busy: int
    queued: int
