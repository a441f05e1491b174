"""Schema-driven fuzzing of the API (schemathesis): no request may get a 5xx or crash the server.

Runs against a real server (`duet api`) on loopback, generated from its own
/openapi.json: ≤ 20 valid-shaped and ≤ 20 invalid cases per operation (schemathesis strategies
driven by hypothesis directly: its pytest plugin does not work with pytest 9). Accepted runs are
real: one worker, a queue of 2 (so most accepted submissions get the documented 429), and every
run still active afterwards is cancelled. The fuzzer's presets go to a throw-away user folder.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import requests  # a schemathesis dependency
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error, status_code_conformance

from server.api.testing import ApiProcess

TOKEN = "fuzz-token-0123456789"  # ≥ MIN_TOKEN_CHARS
MAX_EXAMPLES = 20
# no shrinking on the happy path; a failure is still reported with its generated case
PHASES = (Phase.explicit, Phase.generate, Phase.target)


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ApiProcess]:
    root = tmp_path_factory.mktemp("api_fuzz")
    env = {"DUET_USER_PRESETS": str(root / "user_presets")}
    srv = ApiProcess(root / "data", token=TOKEN, workers=1, queue_size=2, env=env)
    srv.wait_healthy()
    yield srv
    with srv.client() as c:  # leave nothing running: cancel whatever the fuzzer queued
        for run in c.get("/runs", params={"limit": 500}).json()["items"]:
            if run["status"] in ("queued", "running"):
                c.delete(f"/runs/{run['id']}")
        alive = srv.proc.poll() is None
    srv.stop()
    assert alive, f"the server died under fuzzing:\n{srv.log()}"
    assert "Traceback" not in srv.log(), srv.log()


def _fuzz_operation(
    srv: ApiProcess, session: requests.Session, op, mode: GenerationMode, seen: Counter
) -> None:
    """MAX_EXAMPLES cases of one operation; fails on the first 5xx or undocumented status."""

    @given(case=op.as_strategy(generation_mode=mode))
    @settings(
        max_examples=MAX_EXAMPLES,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
        phases=PHASES,
    )
    def run(case: schemathesis.Case) -> None:
        r = case.call_and_validate(
            base_url=srv.url,
            session=session,
            headers=srv.headers,
            checks=[not_a_server_error, status_code_conformance],
            timeout=15,
        )
        seen[(op.label, r.status_code)] += 1

    run()


def _replay_documented_examples(srv: ApiProcess, session: requests.Session, seen: Counter) -> None:
    """Every request-body example of the OpenAPI document, sent as documented (the generator
    does not replay them under the run request's oneOf): the accepted path is reached for real."""
    doc = session.get(f"{srv.url}/openapi.json", headers=srv.headers, timeout=10).json()
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            media = op.get("requestBody", {}).get("content", {}).get("application/json", {})
            for example in media.get("examples", {}).values():
                r = session.request(
                    method, srv.url + path, json=example["value"], headers=srv.headers, timeout=15
                )
                assert r.status_code < 500, r.text
                seen[(f"{method.upper()} {path}", r.status_code)] += 1


def _fuzz(srv: ApiProcess, mode: GenerationMode) -> Counter:
    """Every operation of the server's own OpenAPI; returns the count of (operation, status)."""
    schema = schemathesis.openapi.from_url(
        f"{srv.url}/openapi.json", headers=srv.headers, timeout=10
    )
    seen: Counter = Counter()
    with requests.Session() as session:
        session.trust_env = False  # loopback only: never through a proxy from the environment
        if mode == GenerationMode.POSITIVE:
            _replay_documented_examples(srv, session, seen)
        for result in schema.get_all_operations():
            op = result.ok()
            _fuzz_operation(srv, session, op, mode, seen)
            assert srv.proc.poll() is None, f"{op.label} killed the server:\n{srv.log()}"
    return seen


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
def test_no_server_errors(fuzz_server: ApiProcess, mode: GenerationMode) -> None:
    started = time.monotonic()
    seen = _fuzz(fuzz_server, mode)
    elapsed = time.monotonic() - started
    statuses = Counter(status for (_, status), n in seen.items() for _ in range(n))
    print(
        f"\nfuzz {mode.value}: {sum(seen.values())} requests in {elapsed:.1f} s, {dict(statuses)}"
    )
    assert len({label for label, _ in seen}) >= 12  # every operation was exercised
    assert not [k for k in seen if k[1] >= 500]
    if mode == GenerationMode.POSITIVE:  # the documented example: a real run was accepted
        assert seen[("POST /runs", 202)] >= 1, seen


def test_fuzz_left_server_healthy(fuzz_server: ApiProcess) -> None:
    with fuzz_server.client() as c:
        assert c.get("/health").status_code == 200
        assert c.get("/presets/disc_single").status_code == 200
    assert Path(fuzz_server.log_path).is_file()
