"""`POST /sweeps` / `GET /sweeps/ID`: the runs route's checks in-process, one real sweep against
a real `duet api` (uvicorn, a loopback Dask cluster inside it)."""

from __future__ import annotations

import csv
import io
import time

import pytest
from fastapi.testclient import TestClient
from sweep_helpers import SHORT, non_loopback_sockets

from server.api.app import create_app
from server.api.routes_sweeps import MAX_API_VARIANTS
from server.api.testing import ApiProcess


@pytest.fixture
def client(tmp_path):
    return TestClient(create_app(data_dir=tmp_path / "data", workers=1))


@pytest.mark.parametrize(
    ("body", "status", "words"),
    [
        (
            {"preset": "disc_single", "vary": ["cell.frictoin=0.1,0.2"]},
            422,
            ["cell.frictoin", "unknown field"],
        ),
        ({"preset": "disc_single", "vary": ["cell.friction=0.1:0.2"]}, 422, ["LOW:HIGH:COUNT"]),
        ({"preset": "disc_single", "vary": ["cell.friction=0.1,nan"]}, 422, ["finite"]),
        ({"preset": "disc_single", "vary": ["cell.friction=uniform:0:1"]}, 422, ["samples"]),
        ({"preset": "disc_single", "vary": []}, 422, ["vary"]),
        (
            {"preset": "disc_single", "vary": ["cell.friction=0.05:0.3:65"]},
            422,
            ["65 variants", str(MAX_API_VARIANTS)],
        ),
        ({"preset": "disc_single", "vary": ["cell.friction=0.1"], "samples": 0}, 422, ["samples"]),
        ({"preset": "disc_single", "vary": ["cell.friction=0.1"], "bogus": 1}, 422, ["bogus"]),
        (
            {
                "preset": "disc_single",
                "vary": ["cell.friction=0.1"],
                "overrides": ["moves.track.max_duration_s=-1"],
            },
            422,
            ["max_duration_s"],
        ),
        (
            {"preset": "disc_single", "vary": ["moves.track.max_duration_s=1,99999"]},
            422,
            ["max_duration_s"],
        ),
        ({"preset": "no_such_preset", "vary": ["cell.friction=0.1"]}, 404, ["no_such_preset"]),
        ({"vary": ["cell.friction=0.1"]}, 422, ["exactly one"]),
    ],
)
def test_bad_sweep_requests_name_the_field(client, body, status, words):
    r = client.post("/sweeps", json=body)
    assert r.status_code == status, r.text
    text = r.text
    for w in words:
        assert w in text, text


def test_unknown_sweep_is_404(client):
    r = client.get("/sweeps/0123456789abcdef")
    assert r.status_code == 404 and "no sweep" in r.json()["detail"]


@pytest.mark.slow
def test_a_sweep_over_the_api(tmp_path):
    srv = ApiProcess(tmp_path / "data", workers=1).wait_healthy()
    try:
        with srv.client() as c:
            body = {"preset": "disc_single", "overrides": SHORT,
                    "vary": ["cell.friction=0.05,0.3"]}  # fmt: skip
            r = c.post("/sweeps", json=body)
            assert r.status_code == 202, r.text
            assert r.json()["variants"] == 2
            url = r.headers["Location"]
            deadline, seen = time.monotonic() + 120, set()
            while time.monotonic() < deadline:
                d = c.get(url).json()
                seen.add((d["status"], d["finished"]))
                if d["status"] in ("done", "failed"):
                    break
                time.sleep(0.3)
            assert d["status"] == "done", (d, srv.log())
            assert d["finished"] == d["total"] == 2 and d["progress"] == 1.0
            assert d["outcomes"] == {"completed": 2}
            assert sorted(r["cell.friction"] for r in d["rows"]) == [0.05, 0.3]
            assert all(r["tracking.force_error_rms_n"] > 0 for r in d["rows"])
            table = list(csv.DictReader(io.StringIO(c.get(d["table_url"]).text)))
            assert [row["variant"] for row in table] == [r["variant"] for r in d["rows"]]
            page = c.get(d["report_url"])
            assert page.status_code == 200 and "outcome map" in page.text
            # uvicorn, the run workers and the Dask cluster inside the server: loopback only
            assert non_loopback_sockets([srv.proc.pid]) == []
    finally:
        srv.stop()
    assert "Traceback" not in srv.log(), srv.log()
