"""The HTTP API: validation in-process (TestClient), everything else against a real server.

In-process tests create the app without entering the queue, so no worker process starts. The
real-server tests run `duet api` (`python -m server.cli api`) on a free loopback port,
with worker processes, the websocket stream, cancel, SIGKILL + restart, and compare a run's
metrics with `duet run` of the same preset. Runs are kept short with an override.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse
from websockets.sync.client import connect as ws_connect

from server.api.app import DataDirBusyError, create_app
from server.api.options import resolve_token
from server.api.server import api_main, check_bind, is_loopback, start_api_background
from server.api.store import RunStore
from server.api.testing import REPO, ApiProcess, free_port, pid_alive, worker_pids
from server.session.runner import TIMING_KEYS
from task_library.storage import load

SHORT = ["moves.track.max_duration_s=1.0"]  # ~2 s simulated: ends `timeout`, fine for plumbing
pytestmark = pytest.mark.usefixtures("user_presets")  # each test: its own user presets
TOKEN = "test-token-123-abcdef"  # ≥ MIN_TOKEN_CHARS


def _wait(client: httpx.Client, run_id: str, until: set[str], timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = client.get(f"/runs/{run_id}").json()
        if r["status"] in until:
            return r
        time.sleep(0.05)
    raise TimeoutError(f"run {run_id} still {r['status']} after {timeout} s")


def _wait_progress(client: httpx.Client, run_id: str, timeout: float = 60.0) -> None:
    """Until the run is running and has reported progress (its worker is in the loop)."""
    deadline = time.monotonic() + timeout
    while (run := client.get(f"/runs/{run_id}").json())["progress"] <= 0.0:
        assert run["status"] in ("queued", "running"), run
        assert time.monotonic() < deadline, f"run {run_id} made no progress in {timeout} s"
        time.sleep(0.05)


def _strip(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING_KEYS}


def _short_spec(name: str = "tiny") -> dict[str, Any]:
    spec = load("disc_single").model_dump(mode="json", exclude_none=True)
    spec["name"] = name
    for m in spec["moves"]:
        m["max_duration_s"] = 1.0
    return spec


def _hold_spec() -> dict[str, Any]:
    """disc_single's cell holding still in free air for 900 s simulated, the longest run the
    schema allows: certain to be still running when a test acts on it mid-run (cancel, kill,
    restart) on any machine. Its physics alone runs at ~45× real time here (~20 s for the run);
    ending within the few milliseconds such a test takes would need ~10⁵× (a full disc_single,
    ~34 s simulated, ends in ~1.3 s here: a fast machine could finish it before the request)."""
    spec = load("disc_single").model_dump(mode="json", exclude_none=True)
    spec["name"] = "hold"
    spec["moves"] = [{"name": "hold", "stop": {"time_s": 900.0}, "max_duration_s": 900.0}]
    return spec


LONG = {"spec": _hold_spec()}


# --- in-process: catalogue, presets, validation -------------------------------------------
def test_catalogue_routes(client: TestClient) -> None:
    assert client.get("/health").json()["status"] == "ok"
    assert [s["name"] for s in client.get("/scenes").json()] == ["duet_cell"]
    wps = {w["name"]: w for w in client.get("/workpieces").json()}
    assert "disc" in wps and wps["disc"]["params"]["radius_m"] == pytest.approx(0.1)
    names = {p["name"]: p["source"] for p in client.get("/presets").json()}
    assert names["disc_single"] == "shipped"
    preset = client.get("/presets/disc_single").json()
    assert preset == load("disc_single").model_dump(mode="json", exclude_none=True)
    doc = client.get("/openapi.json").json()
    assert {
        "/health",
        "/scenes",
        "/workpieces",
        "/presets",
        "/presets/{name}",
        "/runs",
        "/runs/{run_id}",
        "/runs/{run_id}/telemetry",
        "/runs/{run_id}/report",
    } <= set(doc["paths"])
    assert doc["paths"]["/presets/{name}"]["put"]["requestBody"]["content"]["application/json"][
        "schema"
    ] == {"$ref": "#/components/schemas/Preset"}
    assert "Preset" in doc["components"]["schemas"]
    assert client.get("/docs").status_code == 200


def test_user_preset_create_replace_delete(client: TestClient, user_presets: Path) -> None:
    spec = _short_spec("other_name")  # the path's name wins
    r = client.put("/presets/mine", json=spec)
    assert r.status_code == 201 and r.json() == {"name": "mine", "source": "user", "created": True}
    assert (user_presets / "mine.toml").is_file()
    assert client.get("/presets/mine").json()["name"] == "mine"
    spec["description"] = "changed"
    assert client.put("/presets/mine", json=spec).status_code == 200
    assert client.get("/presets/mine").json()["description"] == "changed"
    assert {"name": "mine", "source": "user", "description": "changed"} in client.get(
        "/presets"
    ).json()
    assert client.delete("/presets/mine").status_code == 204
    assert client.delete("/presets/mine").status_code == 404
    assert client.get("/presets/mine").status_code == 404


def test_shipped_presets_are_read_only(client: TestClient) -> None:
    spec = _short_spec()
    assert client.put("/presets/disc_single", json=spec).status_code == 403
    assert client.delete("/presets/disc_single").status_code == 403
    assert client.get("/presets/disc_single").status_code == 200


def test_invalid_preset_is_422_with_field_value_and_rule(
    client: TestClient, user_presets: Path
) -> None:
    spec = _short_spec()
    spec["cell"]["compliance_n_mm"] = -3
    spec["moves"][0]["gains"] = {"force_gain_per_s": 500}
    r = client.put("/presets/bad", json=spec)
    assert r.status_code == 422
    problems = r.json()["problems"]
    assert any(
        p.startswith("cell.compliance_n_mm:") and "greater than 0" in p and "-3" in p
        for p in problems
    ), problems
    assert any(p.startswith("moves.0.gains.force_gain_per_s:") and "500" in p for p in problems)
    for body in (b"{not json", b"[1, 2]", b"[" * 20000 + b"]" * 20000):
        r = client.put("/presets/bad", content=body, headers={"content-type": "application/json"})
        assert r.status_code == 422, body[:20]
    # nothing half-written: no preset and no temporary file was left behind
    assert not user_presets.exists() or list(user_presets.iterdir()) == []


@pytest.mark.parametrize("name", ["..", "a.toml", "pyproject.toml", "x y", "-lead", "a" * 65])
def test_names_that_leave_the_user_folder_are_rejected(client: TestClient, name: str) -> None:
    for r in (
        client.get(f"/presets/{name}"),
        client.put(f"/presets/{name}", json=_short_spec()),
        client.delete(f"/presets/{name}"),
    ):
        assert r.status_code in (400, 404, 422), (name, r.status_code)  # never 2xx or 5xx
    assert client.get("/presets/a.toml").json()["detail"].startswith("preset name 'a.toml'")
    # an encoded slash never reaches a handler as part of a name
    assert client.get("/presets/..%2F..%2Fpyproject").status_code == 404


def test_body_size_limit(client: TestClient) -> None:
    big = b'{"x": "' + b"a" * (300 * 1024) + b'"}'
    headers = {"content-type": "application/json"}
    assert client.put("/presets/big", content=big, headers=headers).status_code == 413
    assert client.post("/runs", content=big, headers=headers).status_code == 413

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while it streams in
        yield b'{"preset": "'
        for _ in range(40):
            yield b"a" * 8192
        yield b'"}'

    assert client.post("/runs", content=chunks(), headers=headers).status_code == 413
    assert client.put("/presets/big", content=chunks(), headers=headers).status_code == 413


def test_run_request_validation(client: TestClient, tmp_path: Path) -> None:
    def post(body: dict) -> httpx.Response:
        return client.post("/runs", json=body)

    assert post({}).status_code == 422
    assert post({"preset": "disc_single", "spec": _short_spec()}).status_code == 422
    assert post({"preset": "no_such_preset"}).status_code == 404
    assert post({"preset": "../etc/passwd"}).status_code == 422
    assert post({"preset": "disc_single", "bogus": 1}).status_code == 422
    r = post({"preset": "disc_single", "overrides": ["moves.track.gains.force_gain_per_s=-1"]})
    assert r.status_code == 422
    assert any("moves.1.gains.force_gain_per_s" in p for p in r.json()["problems"])
    assert post({"preset": "disc_single", "overrides": ["no_equals_sign"]}).status_code == 422
    assert (
        post({"preset": "disc_single", "overrides": ["moves." + "9" * 5000 + ".x=1"]}).status_code
        == 422
    )
    spec = _short_spec()
    spec["cell"]["workpiece"] = "no_such_part"
    r = post({"spec": spec})
    assert r.status_code == 422 and "cell.workpiece" in r.json()["detail"]
    spec["cell"]["workpiece"] = "/etc/../etc/hosts.stl"  # meshes only from the user folder
    assert post({"spec": spec}).status_code == 422
    spec["cell"]["workpiece"] = "disc"
    spec["cell"]["workpiece_params"] = {"wobble": 1.0}
    assert post({"spec": spec}).status_code == 422
    spec = _short_spec()
    del spec["moves"]
    r = post({"spec": spec})
    assert r.status_code == 422 and any(p.startswith("moves:") for p in r.json()["problems"])
    assert client.get("/runs?limit=0").status_code == 422
    assert client.get("/runs?offset=-1").status_code == 422
    assert client.get("/runs?offset=99999999999999999999").status_code == 422
    r = client.get("/runs?status=finished")
    assert r.status_code == 422 and "'queued', 'running', 'done'" in r.json()["problems"][0]
    page = client.get("/runs?offset=0&limit=5").json()
    assert page == {"total": 0, "offset": 0, "limit": 5, "items": []}
    assert not list((tmp_path / "data" / "runs").iterdir())  # nothing was queued


def test_unknown_run_ids_are_404(client: TestClient) -> None:
    for path in ("/runs/nope", "/runs/nope/telemetry", "/runs/nope/report"):
        assert client.get(path).status_code == 404
    assert client.delete("/runs/nope").status_code == 404
    with client.websocket_connect("/runs/nope/stream") as ws:
        assert "error" in ws.receive_json()


def test_full_queue_is_429_with_retry_after_and_queued_runs_cancel(tmp_path: Path) -> None:
    # One worker, two queue slots, runs of 900 s simulated (LONG): whether or not the worker
    # has finished importing MuJoCo, the queue is full by the fourth submission at the latest,
    # the last run accepted waits behind a long one, and none has ended when it is cancelled.
    app = create_app(data_dir=tmp_path / "data", workers=1, queue_size=2)
    with TestClient(app) as c:
        accepted: list[str] = []
        for _ in range(4):
            r = c.post("/runs", json=LONG)
            if r.status_code != 202:
                break
            assert r.headers["location"] == r.json()["url"]
            accepted.append(r.json()["id"])
        assert r.status_code == 429 and int(r.headers["retry-after"]) > 0, r.text
        assert "queue is full" in r.json()["detail"]
        assert 2 <= len(accepted) <= 3
        last = accepted[-1]
        assert c.get(f"/runs/{last}").json()["status"] == "queued"
        assert c.get(f"/runs/{last}/telemetry").status_code == 409
        for run_id in reversed(accepted):  # queued ones first, then whichever is running
            r = c.delete(f"/runs/{run_id}")
            assert r.status_code == 200 and r.json()["status"] == "cancelled"
            assert c.delete(f"/runs/{run_id}").status_code == 409
        assert c.get("/runs").json()["total"] == len(accepted)
        assert c.post("/runs", json={"preset": "disc_single"}).status_code == 202  # room again


def test_token_guards_every_route_but_health(tmp_path: Path) -> None:
    with TestClient(create_app(data_dir=tmp_path / "data", token=TOKEN)) as c:
        assert c.get("/health").status_code == 200
        for path in ("/presets", "/scenes", "/runs", "/openapi.json", "/docs", "/runs/x"):
            r = c.get(path)
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", path
            assert c.get(path, headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.put("/presets/x", json={}).status_code == 401
        ok = {"Authorization": f"Bearer {TOKEN}"}
        assert c.get("/presets", headers=ok).status_code == 200
        assert c.get("/presets", headers={"Authorization": f"bearer {TOKEN}"}).status_code == 200
        assert c.get("/presets", headers={"Authorization": TOKEN}).status_code == 401
        assert c.get("/presets", headers={"Authorization": f"Basic {TOKEN}"}).status_code == 401
        with pytest.raises(WebSocketDenialResponse), c.websocket_connect("/runs/x/stream"):
            pass
        doc = c.get("/openapi.json", headers=ok).json()
        assert "HTTPBearer" in doc["components"]["securitySchemes"]


def test_one_server_per_data_dir(tmp_path: Path) -> None:
    app = create_app(data_dir=tmp_path / "data")
    with pytest.raises(DataDirBusyError):
        create_app(data_dir=tmp_path / "data")
    app.state.ctx.close()
    create_app(data_dir=tmp_path / "data").state.ctx.close()  # released on close


def test_non_loopback_bind_needs_a_token(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DUET_API_TOKEN", raising=False)
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("example.org")
    check_bind("0.0.0.0", "secret")  # allowed with a token (not started here)
    assert api_main(["--host", "0.0.0.0", "--data-dir", str(tmp_path / "d")]) == 2
    assert "refusing to serve the API on 0.0.0.0 without a token" in capsys.readouterr().err
    # the real entry point too, and without a token in the environment
    env = {k: v for k, v in os.environ.items() if k != "DUET_API_TOKEN"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "api",
            "--host",
            "::",
            "--data-dir",
            str(tmp_path / "d"),
        ],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "without a token" in proc.stderr
    assert not (tmp_path / "d").exists()  # refused before touching anything


def test_background_server_as_duet_serve_starts_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("DUET_API_TOKEN", TOKEN)  # `duet serve` without --token takes it too
    port = free_port()
    handle = start_api_background("127.0.0.1", port, resolve_token(None, None), tmp_path / "a")
    try:
        assert handle.url == f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=handle.url, trust_env=False, timeout=5) as c:
            assert c.get("/health").json()["status"] == "ok"
            assert c.get("/presets/disc_single").status_code == 401
            ok = {"Authorization": f"Bearer {TOKEN}"}
            assert c.get("/presets/disc_single", headers=ok).status_code == 200
        with pytest.raises(OSError, match="did not start"):  # the port is taken
            start_api_background("127.0.0.1", port, None, tmp_path / "b", timeout=5)
        create_app(data_dir=tmp_path / "b").state.ctx.close()  # the failed start let go of it
    finally:
        handle.stop()
    assert not handle.thread.is_alive()
    create_app(data_dir=tmp_path / "a").state.ctx.close()  # released by the shutdown


# --- a real server: uvicorn + worker processes ---------------------------------------------
@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiProcess]:
    root = tmp_path_factory.mktemp("api_server")
    env = {"DUET_USER_PRESETS": str(root / "user_presets")}
    srv = ApiProcess(root / "data", token=TOKEN, workers=1, env=env).wait_healthy()
    yield srv
    srv.stop()


@pytest.fixture
def api(server: ApiProcess) -> Iterator[httpx.Client]:
    with server.client() as c:
        yield c


def test_real_server_requires_the_token(server: ApiProcess) -> None:
    with httpx.Client(base_url=server.url, trust_env=False) as anon:
        assert anon.get("/health").status_code == 200
        assert anon.get("/presets").status_code == 401
        assert anon.post("/runs", json={"preset": "disc_single"}).status_code == 401
    url = server.url.replace("http", "ws") + "/runs/x/stream"
    with pytest.raises(Exception, match="401"):
        ws_connect(url, proxy=None, open_timeout=5).close()


def test_real_server_catalogue_and_docs(api: httpx.Client) -> None:
    assert [s["name"] for s in api.get("/scenes").json()] == ["duet_cell"]
    assert "ring_3d" in {w["name"] for w in api.get("/workpieces").json()}
    assert "disc_single" in {p["name"] for p in api.get("/presets").json()}
    preset = api.get("/presets/disc_single").json()
    assert preset == load("disc_single").model_dump(mode="json", exclude_none=True)
    assert api.get("/presets/nope").status_code == 404
    assert "/runs/{run_id}" in api.get("/openapi.json").json()["paths"]
    assert "swagger" in api.get("/docs").text.lower()


def test_run_stream_results_and_parity_with_duet_run(
    server: ApiProcess, api: httpx.Client, tmp_path: Path
) -> None:
    r = api.post("/runs", json={"preset": "disc_single", "overrides": SHORT})
    assert r.status_code == 202
    run_id = r.json()["id"]
    url = server.url.replace("http", "ws") + f"/runs/{run_id}/stream"
    messages = []
    with ws_connect(url, additional_headers=server.headers, proxy=None, open_timeout=10) as ws:
        for raw in ws:  # ends when the server closes after the final message
            messages.append(json.loads(raw))
    assert messages[-1]["status"] == "done" and messages[-1]["outcome"] == "timeout"
    progress = [m["progress"] for m in messages]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert any(m["live"] and "sim_time_s" in m["live"] for m in messages)
    run = api.get(f"/runs/{run_id}").json()
    # ≤ 10 Hz, counted against the server's own clock (the run's start and end as it recorded
    # them), not the client's receive times, which a loaded machine bunches up: the stream
    # polls every 0.1 s and sends only what changed, so at most one message per poll while the
    # run is running, plus the one while it was queued and the final one
    span_s = (
        datetime.fromisoformat(run["finished_at"]) - datetime.fromisoformat(run["started_at"])
    ).total_seconds()
    assert len(messages) <= 10.5 * span_s + 3, (len(messages), span_s)

    assert run["status"] == "done" and run["progress"] == 1.0
    assert run["started_at"] and run["finished_at"] and run["created_at"] <= run["started_at"]
    csv = api.get(run["telemetry_url"])
    assert csv.headers["content-type"].startswith("text/csv") and csv.text.startswith("time_s,")
    html = api.get(run["report_url"])
    assert html.headers["content-type"].startswith("text/html") and "<img" in html.text
    ids = [x["id"] for x in api.get("/runs", params={"limit": 500}).json()["items"]]
    assert run_id in ids

    # the same preset through `duet run`: identical metrics.json apart from timing fields
    out = tmp_path / "cli"
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "run",
            "disc_single",
            "--quiet",
            "--out",
            str(out),
            *(a for s in SHORT for a in ("--set", s)),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert cli.returncode in (0, 1), cli.stderr
    expected = json.loads((out / "metrics.json").read_text())
    stored = json.loads((server.data_dir / "runs" / run_id / "metrics.json").read_text())
    assert _strip(stored) == _strip(expected)
    assert _strip(run["metrics"]) == _strip(expected)


def test_spec_run_and_paging(api: httpx.Client) -> None:
    r = api.post("/runs", json={"spec": _short_spec("tiny_spec")})
    assert r.status_code == 202
    run = _wait(api, r.json()["id"], {"done", "failed"})
    assert run["status"] == "done", run["error"]
    assert run["preset"] == "tiny_spec" and run["source"] == "spec"
    assert run["spec"] == _short_spec("tiny_spec")
    total = api.get("/runs").json()["total"]
    pages = [api.get("/runs", params={"offset": o, "limit": 1}).json() for o in range(total)]
    assert len({p["items"][0]["id"] for p in pages}) == total
    assert pages[0]["items"][0]["id"] == run["id"]  # newest first
    assert api.get("/runs", params={"offset": total}).json()["items"] == []
    done = api.get("/runs", params={"status": "done", "limit": 500}).json()
    assert run["id"] in {r["id"] for r in done["items"]}
    assert {r["status"] for r in done["items"]} == {"done"} and done["total"] == len(done["items"])
    assert api.get("/runs", params={"status": "queued"}).json()["total"] == 0


def test_preset_put_then_run_over_http(api: httpx.Client) -> None:
    assert api.put("/presets/via_api", json=_short_spec()).status_code in (200, 201)
    r = api.post("/runs", json={"preset": "via_api"})
    assert r.status_code == 202
    assert _wait(api, r.json()["id"], {"done", "failed"})["status"] == "done"
    assert api.delete("/presets/via_api").status_code == 204


def test_cancel_a_running_run_terminates_its_worker(server: ApiProcess, api: httpx.Client) -> None:
    run_id = api.post("/runs", json=LONG).json()["id"]  # still running when cancelled
    _wait_progress(api, run_id)
    workers_before = worker_pids(server.proc.pid)
    assert len(workers_before) == 1
    r = api.delete(f"/runs/{run_id}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert api.get(f"/runs/{run_id}").json()["status"] == "cancelled"
    assert api.get(f"/runs/{run_id}/report").status_code == 409
    deadline = time.monotonic() + 10
    while any(pid_alive(p) for p in workers_before):
        assert time.monotonic() < deadline, "the cancelled run's worker is still alive"
        time.sleep(0.05)
    # a replacement worker takes the next run
    nxt = api.post("/runs", json={"preset": "disc_single", "overrides": SHORT}).json()["id"]
    assert _wait(api, nxt, {"done", "failed"})["status"] == "done"


def test_a_crashed_worker_fails_its_run_and_is_replaced(
    server: ApiProcess, api: httpx.Client
) -> None:
    run_id = api.post("/runs", json=LONG).json()["id"]  # still running when its worker dies
    _wait_progress(api, run_id)
    (pid,) = worker_pids(server.proc.pid)
    os.kill(pid, signal.SIGKILL)  # what a segfault or the OOM killer looks like
    run = _wait(api, run_id, {"failed", "done", "cancelled"}, timeout=120)  # a hang guard
    assert run["status"] == "failed" and "worker process died" in run["error"], run
    nxt = api.post("/runs", json={"preset": "disc_single", "overrides": SHORT}).json()["id"]
    assert _wait(api, nxt, {"done", "failed"})["status"] == "done"
    assert server.proc.poll() is None


def test_restart_after_sigkill_keeps_finished_runs_and_fails_interrupted(
    tmp_path: Path,
) -> None:
    env = {"DUET_USER_PRESETS": str(tmp_path / "user_presets")}
    srv = ApiProcess(tmp_path / "data", workers=1, env=env).wait_healthy()
    try:
        with srv.client() as c:
            done_id = c.post("/runs", json={"preset": "disc_single", "overrides": SHORT}).json()[
                "id"
            ]
            done = _wait(c, done_id, {"done", "failed"})
            assert done["status"] == "done"
            files = {p.name: p.read_bytes() for p in (srv.data_dir / "runs" / done_id).iterdir()}
            assert {"metrics.json", "telemetry.csv", "report.html"} <= set(files)
            running_id = c.post("/runs", json=LONG).json()["id"]  # running when killed
            queued_id = c.post("/runs", json={"preset": "disc_single"}).json()["id"]
            _wait_progress(c, running_id)
        workers = worker_pids(srv.proc.pid)
        assert workers
        srv.kill()
        deadline = time.monotonic() + 10  # orphaned workers notice and exit
        while any(pid_alive(p) for p in workers):
            assert time.monotonic() < deadline, "workers outlived their killed server"
            time.sleep(0.1)
    finally:
        srv.stop()

    again = ApiProcess(tmp_path / "data", workers=1, env=env).wait_healthy()
    try:
        with again.client() as c:
            assert c.get(f"/runs/{done_id}").json() == done
            assert c.get(f"/runs/{done_id}/telemetry").content == files["telemetry.csv"]
            assert c.get(f"/runs/{done_id}/report").content == files["report.html"]
            for rid in (running_id, queued_id):
                r = c.get(f"/runs/{rid}").json()
                assert r["status"] == "failed" and "interrupted" in r["error"], r
            assert c.get("/runs").json()["total"] == 3
            # a clean stop (SIGTERM, as systemd or Ctrl-C) also records why a run ended
            stopped_id = c.post("/runs", json=LONG).json()["id"]  # running when stopped
            _wait_progress(c, stopped_id)
        again.stop()
        # uvicorn shuts down cleanly, then re-raises the SIGTERM it caught
        assert again.proc.returncode in (0, -signal.SIGTERM), again.log()
        assert "Application shutdown complete" in again.log()
    finally:
        again.stop()
    store = RunStore(tmp_path / "data" / "runs.sqlite")
    try:
        r = store.get(stopped_id)
        assert r is not None and r.status == "failed" and "shut down" in (r.error or ""), r
    finally:
        store.close()
