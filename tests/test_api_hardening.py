"""The API under abuse: each request that once exhausted or misled it, sent again.

In-process (TestClient, no worker starts) for what is refused before a run is queued; a real
`duet api` on loopback for what only a real server shows: the Host/Origin door, slow clients, the
connection limit, worker memory and wall-clock limits, orphaned workers and result folders.
"""

from __future__ import annotations

import json
import os
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect as ws_connect

from server.api.app import Retention, create_app
from server.api.options import MIN_TOKEN_CHARS, TokenError, resolve_token
from server.api.store import RunStore
from server.api.testing import REPO, ApiProcess, pid_alive, worker_pids
from server.session import telemetry
from task_library.storage import load

pytestmark = pytest.mark.usefixtures("user_presets")  # each test: its own user presets
TOKEN = "hardening-token-0123456789"


def _spec(**changes) -> dict:
    spec = load("disc_single").model_dump(mode="json", exclude_none=True)
    spec["name"] = "abuse"
    spec.update(changes)
    return spec


def _problems(r: httpx.Response) -> str:
    body = r.json()
    assert set(body) == {"detail", "problems"}, body
    return body["detail"] + " | " + " | ".join(body["problems"])


# --- 2 + 3: bounded work, refused before the 202 --------------------------------------------
@pytest.mark.parametrize(
    ("override", "names"),
    [
        ("cell.workpiece_params.segments=20000", ["segments", "10000"]),
        ("cell.workpiece_params.segments=2000", ["segments", "16…1024"]),
        ("cell.workpiece_params.segments=1e8", ["workpiece_params", "10000"]),
        ("cell.workpiece_params.radius_m=1e300", ["workpiece_params", "10000"]),
        ("cell.workpiece_params.radius_m=5.0", ["radius_m", "(0, 1] m"]),
        ("cell.seed=-1", ["cell.seed", "greater than or equal to 0"]),
        ("moves.*.max_duration_s=3600", ["max_duration_s", "900"]),
        ("cell.friction=1e300", ["cell.friction", "2"]),
        ("moves.track.directions.z.force_n=1e9", ["force_n", "2000"]),
    ],
)
def test_oversize_work_is_422_naming_the_field_and_the_bound(
    client: TestClient, override: str, names: list[str]
) -> None:
    r = client.post("/runs", json={"preset": "disc_single", "overrides": [override]})
    assert r.status_code == 422, r.text
    text = _problems(r)
    for name in names:
        assert name in text, text
    assert client.get("/runs").json()["total"] == 0  # nothing was queued


def test_fifty_long_moves_are_refused_by_their_sum(client: TestClient) -> None:
    spec = _spec()
    move = spec["moves"][-1]
    spec["moves"] = [{**move, "name": f"m{i}", "max_duration_s": 600.0} for i in range(50)]
    r = client.post("/runs", json={"spec": spec})
    assert r.status_code == 422
    assert "add up to 30000 s" in _problems(r) and "at most 900 s" in _problems(r)
    spec["moves"] = spec["moves"][:51]
    spec["moves"].append({**move, "name": "one_too_many"})
    assert "at most 50" in _problems(client.post("/runs", json={"spec": spec}))


def test_telemetry_rows_are_bounded(client: TestClient) -> None:
    spec = _spec()
    spec["cell"]["control_period_ms"] = 1
    spec["moves"] = [{**m, "max_duration_s": 300.0} for m in spec["moves"][:2]]  # 600 s at 1 ms
    r = client.post("/runs", json={"spec": spec})
    assert r.status_code == 422
    assert "telemetry rows" in _problems(r) and "300000" in _problems(r)


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        (b'{"preset": "disc_single", "x": "\xff\xfe"}', "not UTF-8"),
        (b"[" * 990 + b"]" * 990, "nested too deeply"),
        (b'{"preset": "disc_single", "overrides": [], "n": ' + b"9" * 5000 + b"}", "4300"),
        (b'{"preset": ', "JSON decode error"),
    ],
)
def test_bodies_that_cannot_be_read_are_the_documented_422(
    client: TestClient, body: bytes, expected: str
) -> None:
    r = client.post("/runs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert expected in _problems(r)


def test_exactly_one_of_preset_and_spec_is_in_the_schema_and_enforced(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()["components"]["schemas"]["RunRequest"]
    assert schema["oneOf"] == [{"required": ["preset"]}, {"required": ["spec"]}]
    for body in ({}, {"preset": "disc_single", "spec": _spec()}):
        r = client.post("/runs", json=body)
        assert r.status_code == 422 and "exactly one" in _problems(r)


def test_405_lists_every_allowed_method(client: TestClient) -> None:
    r = client.patch("/runs")
    assert r.status_code == 405
    allowed = {m.strip() for m in r.headers["allow"].split(",")}
    assert {"GET", "POST"} <= allowed
    assert "GET" in r.json()["detail"] and "POST" in r.json()["detail"]
    r = client.post("/presets/disc_single")
    assert r.status_code == 405 and {"GET", "PUT", "DELETE"} <= set(r.headers["allow"].split(", "))


# --- 4: the same rules at every door --------------------------------------------------------
def test_put_preset_refuses_what_post_runs_refuses(client: TestClient, user_presets: Path) -> None:
    outside = _spec(name="escape")
    outside["cell"]["workpiece"] = "../../etc/part.stl"
    big = _spec(name="big")
    big["cell"]["workpiece_params"] = {"segments": 20000}
    for spec in (outside, big):
        run = client.post("/runs", json={"spec": spec})
        put = client.put(f"/presets/{spec['name']}", json=spec)
        assert run.status_code == put.status_code == 422, (run.text, put.text)
        assert not (user_presets / f"{spec['name']}.toml").exists()
        # and no server path in what the client is told
        assert str(user_presets) not in put.text and str(REPO) not in put.text


def test_an_override_value_is_never_cut_to_its_first_line(client: TestClient) -> None:
    r = client.post(
        "/runs",
        json={"preset": "disc_single", "overrides": ['description="a"\n[cell]\nworkpiece="disc"']},
    )
    assert r.status_code == 422 and "line break" in _problems(r)


# --- 6: storage ------------------------------------------------------------------------------
def test_user_preset_quota(client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DUET_MAX_USER_PRESETS", "2")
    for name in ("q1", "q2"):
        assert client.put(f"/presets/{name}", json=_spec(name=name)).status_code == 201
    r = client.put("/presets/q3", json=_spec(name="q3"))
    assert r.status_code == 422 and "limit is 2" in _problems(r)
    assert client.put("/presets/q1", json=_spec(name="q1")).status_code == 200  # replacing is fine


def test_retention_keeps_the_newest_and_removes_their_folders(tmp_path: Path) -> None:
    data = tmp_path / "data"
    (data / "runs").mkdir(parents=True)
    store = RunStore(data / "runs.sqlite")
    for i in range(5):
        rid = f"run{i}"
        store.insert(rid, preset="p", source="preset", overrides=[], spec={}, base_dir=None)
        store.mark_running(rid)
        store.mark_done(rid, {"outcome": "completed"})
        (data / "runs" / rid).mkdir()
        (data / "runs" / rid / "metrics.json").write_text("{}")
    store.insert("failed0", preset="p", source="preset", overrides=[], spec={}, base_dir=None)
    store.mark_failed("failed0", "boom")
    (data / "runs" / "failed0").mkdir()  # a half-written result of a failed run
    (data / "runs" / "stray").mkdir()  # a folder no record owns
    store.close()
    app = create_app(data_dir=data, retention=Retention(keep_runs=3, keep_days=None))
    try:
        ids = app.state.ctx.store.ids()
        assert ids == {"failed0", "run4", "run3"}, ids  # the newest three finished runs
        left = {p.name for p in (data / "runs").iterdir()}
        assert left == {"run4", "run3"}, left  # failed and stray folders gone, old ones pruned
    finally:
        app.state.ctx.close()


# --- tokens ------------------------------------------------------------------------------------
def test_token_sources_and_minimum_length(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.delenv("DUET_API_TOKEN", raising=False)
    assert resolve_token(None, None) is None
    f = tmp_path / "token"
    f.write_text(TOKEN + "\n")
    assert resolve_token(None, f) == TOKEN
    assert capsys.readouterr().err == ""
    assert resolve_token(TOKEN, None) == TOKEN
    assert "visible to every user" in capsys.readouterr().err  # --token shows in `ps`
    monkeypatch.setenv("DUET_API_TOKEN", TOKEN)
    assert resolve_token(None, None) == TOKEN
    with pytest.raises(TokenError, match=f"at least {MIN_TOKEN_CHARS}"):
        resolve_token("short", None)
    with pytest.raises(TokenError, match="--token-file"):
        resolve_token(None, tmp_path / "missing")


# --- a real server ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiProcess]:
    root = tmp_path_factory.mktemp("hardening")
    env = {"DUET_USER_PRESETS": str(root / "user_presets")}
    srv = ApiProcess(root / "data", workers=1, env=env).wait_healthy()
    yield srv
    srv.stop()


def test_dns_rebinding_host_is_refused(real: ApiProcess) -> None:
    spec = _spec(name="x")
    with real.client() as c:
        evil = c.put("/presets/x", json=spec, headers={"Host": f"attacker.test:{real.port}"})
        assert evil.status_code == 403 and "attacker.test" in evil.json()["detail"]
        assert c.get("/health", headers={"Host": f"localhost:{real.port}"}).status_code == 200
        assert c.get("/health", headers={"Host": f"127.0.0.1:{real.port + 1}"}).status_code == 403
    run_ws = f"ws://127.0.0.1:{real.port}/runs/none/stream"
    with pytest.raises(InvalidStatus) as denied:
        ws_connect(run_ws, origin="http://attacker.test", open_timeout=5).close()
    assert denied.value.response.status_code == 403
    with ws_connect(run_ws, origin=f"http://127.0.0.1:{real.port}", open_timeout=5) as ws:
        assert "error" in json.loads(ws.recv(timeout=5))  # same origin: answered (unknown run)


def test_a_slow_client_is_cut_off_and_others_are_served(real: ApiProcess) -> None:
    """One header byte per second: uvicorn's keep-alive timer alone would wait for ever."""
    deadline_s = 10.0  # server.api.slow_clients.REQUEST_DEADLINE_S
    with socket.create_connection(("127.0.0.1", real.port), timeout=5) as s:
        t0 = time.monotonic()
        request = f"GET /health HTTP/1.1\r\nHost: 127.0.0.1:{real.port}\r\nX-Slow: ".encode()
        closed = False
        for i in range(int(deadline_s * 3)):  # bounded: at most 30 s
            try:
                s.sendall(request[i : i + 1] if i < len(request) else b"a")
                # meanwhile, everyone else is served: well inside the slow request's 10 s, which a
                # server blocked by it would take
                with real.client(timeout=5) as c:
                    assert c.get("/health").status_code == 200
            except (BrokenPipeError, ConnectionResetError):
                closed = True
                break
            s.settimeout(1.0)
            try:
                if s.recv(1024) == b"":
                    closed = True
                    break
            except TimeoutError:
                pass
        elapsed = time.monotonic() - t0
    assert closed, "the slow client was never disconnected"
    assert deadline_s - 1 <= elapsed <= deadline_s + 5, elapsed


def test_connections_beyond_the_limit_get_503_not_a_hang(real: ApiProcess) -> None:
    from server.api.server import MAX_CONCURRENCY

    idle = [socket.create_connection(("127.0.0.1", real.port), timeout=5) for _ in range(70)]
    try:
        assert len(idle) > MAX_CONCURRENCY
        with real.client(timeout=5) as c:
            assert c.get("/health").status_code == 503
    finally:
        for s in idle:
            s.close()
    # the slots come back once the server has seen the connections close: waited for, not a
    # fixed pause (which a loaded machine can outlast); the deadline only guards against a hang
    deadline = time.monotonic() + 30
    with real.client(timeout=5) as c:
        while (status := c.get("/health").status_code) == 503:
            assert time.monotonic() < deadline, "the closed connections' slots never came back"
            time.sleep(0.1)
        assert status == 200


def test_ipv6_loopback_host_works(tmp_path: Path) -> None:
    from server.api.testing import free_port

    port = free_port()
    env = {**os.environ, "DUET_USER_PRESETS": str(tmp_path / "u")}
    env.pop("DUET_API_TOKEN", None)
    cmd = [sys.executable, "-m", "server.cli", "api", "--host", "[::1]", "--api-port", str(port)]
    proc = subprocess.Popen(
        [*cmd, "--data-dir", str(tmp_path / "d"), "--workers", "1"],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with httpx.Client(base_url=f"http://[::1]:{port}", trust_env=False) as c:
                    r = c.get("/health", timeout=1)
                break
            except httpx.HTTPError:
                assert proc.poll() is None and time.monotonic() < deadline
                time.sleep(0.2)
        assert r.status_code == 200
    finally:
        proc.terminate()
        proc.wait(timeout=15)


def test_an_oversize_run_fails_under_the_memory_limit_and_health_stays_fast(
    tmp_path: Path,
) -> None:
    """A worker capped 70 MB above what its imports and compiled kernels take fails a run that
    needs more with the reason; the API answers /health as fast all the while as it did before the run (in
    well under 100 ms on an idle machine), and the next run gets a fresh worker."""
    srv = ApiProcess(
        tmp_path / "data",
        workers=1,
        env={"DUET_USER_PRESETS": str(tmp_path / "u")},
        extra_args=["--worker-memory-mb", "70"],
    ).wait_healthy()
    try:
        with srv.client() as c:
            # the reference: /health on this server, this machine, now, with no run going
            idle = []
            for _ in range(40):
                t0 = time.perf_counter()
                assert c.get("/health").status_code == 200
                idle.append(time.perf_counter() - t0)
                time.sleep(0.05)
            idle_p95 = statistics.quantiles(idle, n=20)[-1]
            # a run that needs more than the cap by construction: the 900 s hold's telemetry
            # (WIDTH floats a row) doubles its in-memory array up to its 64 MB budget, and the
            # step from 32 768 to 65 536 rows holds both arrays at once (~90 MB) — whatever the
            # rest of the run takes (a stored payload identification, the cell's caches)
            assert 32_768 * (1 + 2) * telemetry.ROW_BYTES > 70 * 2**20
            assert 65_536 * telemetry.ROW_BYTES <= telemetry.MEMORY_BUDGET_BYTES
            assert HOLD_S / 0.004 > 65_536
            rid = c.post("/runs", json={"spec": _hold_spec()}).json()["id"]
            # sampled from the post on: the worker's start (imports, kernels: seconds) included,
            # so there are samples however fast the run then fails
            latencies = []
            deadline = time.monotonic() + 240
            while (run := c.get(f"/runs/{rid}").json())["status"] not in ("done", "failed"):
                assert time.monotonic() < deadline, run
                t0 = time.perf_counter()
                assert c.get("/health").status_code == 200
                latencies.append(time.perf_counter() - t0)
                time.sleep(0.05)
            assert run["status"] == "failed", run
            assert "memory" in run["error"] and "70 MB" in run["error"], run["error"]
            assert "\n" not in run["error"] and "/" not in run["error"].replace("N/m", "")
            assert len(latencies) >= 5
            p95 = statistics.quantiles(latencies, n=20)[-1]
            # 100 ms, or 4× the reference on a machine so loaded that the idle server is slow
            # too: a request handled behind the run's work (a blocked event loop) takes the
            # run's seconds, far beyond either
            bound = max(0.1, 4 * idle_p95)
            assert p95 < bound, (
                f"/health p95 {p95 * 1e3:.0f} ms (max {max(latencies) * 1e3:.0f}) during the run, "
                f"bound {bound * 1e3:.0f} ms (idle p95 {idle_p95 * 1e3:.0f} ms)"
            )
    finally:
        srv.stop()


# The run below holds still in free air for the longest simulated time a spec may ask for; the
# limit is a small fraction of what even the physics of that hold costs on this machine, measured
# in this test (the worker also runs the controller every period, so it is slower still).
HOLD_S = 900.0  # task_library.schema.MAX_RUN_DURATION_S (225 000 telemetry rows at 4 ms)
WALL_LIMIT_S = 1.0
MARGIN = 4.0  # the hold's physics alone must cost at least this many times the limit


def _physics_wall_s_per_sim_s(spec: dict) -> float:
    """Wall seconds per simulated second of the spec's MuJoCo cell alone (no controller), the
    best of ten batches of 250 periods: the fastest this machine steps it, a lower bound on
    what a run of that cell costs."""
    import numpy as np

    from server.cell.mujoco_cell import MujocoCell
    from server.session.setup import cell_config, resolve_workpiece
    from task_library.storage import validate

    preset = validate(spec)
    cell = MujocoCell(cell_config(preset, resolve_workpiece(preset)))
    still = np.zeros(12)
    for _ in range(50):  # warm: the kernels loaded, the caches filled
        cell.cycle(still)
    best = float("inf")
    for _ in range(10):
        t0 = time.perf_counter()
        for _ in range(250):
            cell.cycle(still)
        best = min(best, time.perf_counter() - t0)
    return best / (250 * cell.control_period_s)


def _hold_spec() -> dict:
    """disc_single's cell holding still in free air for HOLD_S simulated."""
    return _spec(moves=[{"name": "hold", "stop": {"time_s": HOLD_S}, "max_duration_s": HOLD_S}])


def test_a_run_past_its_wall_clock_limit_is_failed(tmp_path: Path) -> None:
    """A run that cannot end inside the limit on any machine is stopped by it: the worker is
    killed, the run `failed` with the limit in its message, the server not busy after. Without
    the limit the run would end `done` (or outlast the waiting deadline): the test fails."""
    spec = _hold_spec()
    cost = _physics_wall_s_per_sim_s(spec)
    assert HOLD_S * cost >= MARGIN * WALL_LIMIT_S, (
        f"premise: the {HOLD_S:g} s hold's physics alone takes {HOLD_S * cost:.1f} s of wall "
        f"time here (MuJoCo at {1 / cost:.0f}× real time), less than {MARGIN:g}× the "
        f"{WALL_LIMIT_S:g} s limit: the run could end inside it; lower WALL_LIMIT_S"
    )
    srv = ApiProcess(
        tmp_path / "data",
        workers=1,
        env={"DUET_USER_PRESETS": str(tmp_path / "u")},
        extra_args=["--run-timeout-s", f"{WALL_LIMIT_S:g}"],
    ).wait_healthy()
    try:
        with srv.client() as c:
            r = c.post("/runs", json={"spec": spec})
            assert r.status_code == 202, r.text
            rid = r.json()["id"]
            # against a hang only, and generous (a worker's start on a loaded machine included:
            # > 2 min seen): with the limit the run ends WALL_LIMIT_S after it starts; without
            # it, the run ends `done` or is still going at the deadline, and the test fails
            deadline = time.monotonic() + 300
            running: list[int] = []
            while (run := c.get(f"/runs/{rid}").json())["status"] not in ("done", "failed"):
                assert time.monotonic() < deadline, run
                if run["status"] == "running" and not running:
                    running = worker_pids(srv.proc.pid)
                time.sleep(0.05)
            assert running, "the run was never seen running"
            assert run["status"] == "failed", run
            assert f"wall-clock limit of {WALL_LIMIT_S:g} s" in run["error"], run["error"]
            assert c.get("/health").json()["busy"] == 0
            # the worker that ran it was killed (SIGKILL: at once; reaped by the monitor)
            while any(pid_alive(p) for p in running):
                assert time.monotonic() < deadline, f"worker {running} outlived its run's limit"
                time.sleep(0.05)
    finally:
        srv.stop()


def test_workers_die_with_a_killed_server_and_restart_clears_failed_results(
    tmp_path: Path,
) -> None:
    env = {"DUET_USER_PRESETS": str(tmp_path / "u")}
    srv = ApiProcess(tmp_path / "data", workers=1, env=env).wait_healthy()
    with srv.client() as c:
        # the 900 s hold: still running when the server is killed, however fast the machine
        # (a ring_3d_dual, ~1.5 s of wall time here, could end first on a faster one)
        rid = c.post("/runs", json={"spec": _hold_spec()}).json()["id"]
        deadline = time.monotonic() + 90
        while c.get(f"/runs/{rid}").json()["progress"] <= 0.0:
            assert time.monotonic() < deadline
            time.sleep(0.1)
    workers = worker_pids(srv.proc.pid)
    assert workers
    (tmp_path / "data" / "runs" / rid).mkdir(parents=True, exist_ok=True)  # as a run leaves it
    srv.kill()  # SIGKILL: no shutdown code runs in the server
    deadline = time.monotonic() + 2.0
    while any(pid_alive(p) for p in workers):
        assert time.monotonic() < deadline, "an orphaned worker outlived its server"
        time.sleep(0.02)
    srv2 = ApiProcess(tmp_path / "data", workers=1, env=env).wait_healthy()
    try:
        with srv2.client() as c:
            run = c.get(f"/runs/{rid}").json()
            assert run["status"] == "failed"
        assert not (tmp_path / "data" / "runs" / rid).exists()
    finally:
        srv2.stop()


def test_a_failure_message_is_one_line_without_server_paths() -> None:
    from server.api.worker import user_message

    e = FileNotFoundError(
        "[Errno 2] No such file: '/home/op/.local/share/duet/api/runs/x/report.html'\nmore"
    )
    msg = user_message(e)
    assert msg == "FileNotFoundError: [Errno 2] No such file: 'report.html'", msg
    assert "out of memory" in user_message(MemoryError(), 650) and "650 MB" in user_message(
        MemoryError(), 650
    )


def test_workers_outlive_the_request_thread_that_started_them(tmp_path: Path) -> None:
    """A worker's parent-death signal fires when the thread that spawned it ends: spawned from a
    request's pool thread (which ends after ~10 s idle), healthy workers were killed (−9)."""
    srv = ApiProcess(
        tmp_path / "data", workers=1, env={"DUET_USER_PRESETS": str(tmp_path / "u")}
    ).wait_healthy()
    try:
        with srv.client() as c:
            short = {"preset": "disc_single", "overrides": ["moves.*.max_duration_s=0.5"]}
            rid = c.post("/runs", json=short).json()["id"]
            deadline = time.monotonic() + 120
            while c.get(f"/runs/{rid}").json()["status"] not in ("done", "failed"):
                assert time.monotonic() < deadline
                time.sleep(0.1)
            workers = worker_pids(srv.proc.pid)
            assert len(workers) == 1
            time.sleep(15.0)  # past anyio's idle-thread lifetime (10 s)
            assert worker_pids(srv.proc.pid) == workers and pid_alive(workers[0])
            rid = c.post("/runs", json=short).json()["id"]
            while (run := c.get(f"/runs/{rid}").json())["status"] not in ("done", "failed"):
                assert time.monotonic() < deadline + 30
                time.sleep(0.1)
            assert run["status"] == "done", run
    finally:
        srv.stop()
