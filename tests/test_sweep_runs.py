"""Sweeps and tuning for real: runs on a loopback LocalCluster and on a scheduler with two
`dask worker` processes, resume after an interruption, and a tuning that fixes a weak preset."""

from __future__ import annotations

import html
import json
import re
import shlex
import shutil

import pytest
from sweep_helpers import SHORT, loopback_cluster, non_loopback_sockets

from server.cli import main
from server.sweep.table import read_csv
from server.sweep.task import TIMING_COLUMNS
from task_library.overrides import apply_overrides
from task_library.storage import load, to_toml, validate

pytestmark = pytest.mark.slow

VARY = [
    "--vary",
    "cell.friction=uniform:0.05:0.4",
    "--vary",
    "moves.track.gains.force_gain_per_s=2,8",
]
SAMPLE = [*VARY, "--samples", "4", "--seed", "7"]
SETS = [a for s in SHORT for a in ("--set", s)]


def _physics(rows: list[dict]) -> list[dict]:
    """The table without the columns that say how fast and where a run ran."""
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    with loopback_cluster(tmp_path_factory.mktemp("dask"), 2) as (address, procs):
        yield address, procs


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "sweep"
    rc = main(["sweep", "disc_single", *SAMPLE, *SETS, "--workers", "2", "--out", str(out)])
    assert rc == 0
    return out, read_csv(out / "results.csv")


def test_local_sweep_writes_table_report_and_runs(local_sweep):
    out, rows = local_sweep
    assert [int(r["index"]) for r in rows] == [0, 1, 2, 3]
    assert {r["moves.track.gains.force_gain_per_s"] for r in rows} <= {"2", "8"}
    assert all(0.05 <= float(r["cell.friction"]) <= 0.4 for r in rows)
    assert all(r["outcome"] == "completed" for r in rows)
    # a weak force gain tracks visibly worse: the table carries real metrics
    err = {
        r["moves.track.gains.force_gain_per_s"]: float(r["tracking.force_error_rms_n"])
        for r in rows
    }
    assert "2" in err and "8" in err and err["2"] > err["8"]
    for r in rows:  # each variant is a normal run with its own files
        m = json.loads((out / "runs" / r["variant"] / "metrics.json").read_text())
        assert m["outcome"] == r["outcome"]
        assert (out / "runs" / r["variant"] / "report.html").is_file()
    page = (out / "sweep.html").read_text()
    assert page.count("data:image/png;base64,") == 2
    assert "duet run disc_single" in page and "cell.friction=" in page


def test_the_reproducing_command_reproduces_the_worst_variant(local_sweep, tmp_path):
    out, rows = local_sweep
    page = (out / "sweep.html").read_text()
    cmd = re.search(r"<code>(duet run disc_single[^<]*)</code>", page).group(1)
    argv = shlex.split(html.unescape(cmd))[1:]  # without `duet`
    argv[argv.index("--out") + 1] = str(tmp_path / "again")
    main(argv)
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    worst = max(rows, key=lambda r: float(r["tracking.force_error_rms_n"]))  # the first listed
    assert again["tracking"]["force_error_rms_n"] == pytest.approx(
        float(worst["tracking.force_error_rms_n"]), rel=1e-12
    )


def test_interrupted_sweep_resumes_without_rerunning(cluster, local_sweep, tmp_path, capsys):
    src, rows = local_sweep
    out = tmp_path / "sweep"
    shutil.copytree(src, out)
    lines = (out / "results.jsonl").read_text().splitlines()
    # killed while writing the third row: two whole rows and a torn one
    (out / "results.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])
    capsys.readouterr()
    args = ["--address", cluster[0], "--no-run-files", "--out", str(out)]
    assert main(["sweep", "disc_single", *SAMPLE, *SETS, *args]) == 0
    assert "ran 2, resumed 2" in capsys.readouterr().out
    assert _physics(read_csv(out / "results.csv")) == _physics(rows)
    assert len(read_csv(out / "results.csv")) == 4


def test_sweep_across_two_dask_worker_processes_equals_local(cluster, local_sweep, tmp_path):
    address, procs = cluster
    out = tmp_path / "sweep"
    args = ["--address", address, "--no-run-files", "--out", str(out)]
    rc = main(["sweep", "disc_single", *SAMPLE, *SETS, *args])
    assert rc == 0
    rows = read_csv(out / "results.csv")
    assert {r["worker"] for r in rows} == {"cli-worker-0", "cli-worker-1"}
    assert _physics(rows) == _physics(local_sweep[1])
    assert non_loopback_sockets([p.pid for p in procs]) == []


def test_bad_sweep_input_is_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["sweep", "disc_single", "--vary", "cell.frictoin=0.1,0.2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cell.frictoin" in err and "unknown field" in err
    assert main(["sweep", "disc_single", "--vary", "cell.friction=0.1:0.3", "--out", str(out)]) == 2
    assert "LOW:HIGH:COUNT" in capsys.readouterr().err
    args = ["--vary", "cell.friction=0.1", "--workers", "0", "--out", str(out)]
    assert main(["sweep", "disc_single", *args]) == 2
    assert "--workers must be ≥ 1" in capsys.readouterr().err
    args = ["--vary", "cell.friction=0.1", "--address", "127.0.0.1:8786", "--out", str(out)]
    assert main(["sweep", "disc_single", *args]) == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err
    assert not out.exists()


def test_tune_fixes_a_weak_force_gain_on_a_fresh_sample(cluster, tmp_path, capsys):
    """A force gain of 1/s misses 20 N by ~9 N RMS at every friction: the worst case fails a
    3 N limit. The tuned preset must pass on a fresh sample of frictions it was not tuned on."""
    address, _ = cluster
    weak = apply_overrides(load("disc_single"), [*SHORT, "moves.track.gains.force_gain_per_s=1"])
    weak = weak.model_copy(update={"name": "disc_weak"})
    src = tmp_path / "presets" / "disc_weak.toml"
    src.parent.mkdir()
    src.write_text(to_toml(weak))
    out = tmp_path / "tune"
    capsys.readouterr()
    rc = main(["tune", str(src), "--param", "moves.track.gains.force_gain_per_s=0.5:20:log",
               "--robust-over", "cell.friction=0.05:0.4:2", "--objective", "force_error_rms_n",
               "--limit", "3", "--trials", "5", "--check-samples", "2", "--seed", "1",
               "--address", address, "--out", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0, text
    assert re.search(r"original: FAILS", text) and re.search(r"tuned: passes", text)
    summary = json.loads((out / "tune.json").read_text())
    assert summary["check"]["original"]["passes"] is False
    assert summary["check"]["tuned"]["passes"] is True
    first = summary["trials"][0]  # the preset's own gain is tried first, and fails
    assert first["params"] == {"moves.track.gains.force_gain_per_s": 1.0} and not first["passes"]
    tuned_file = src.parent / "disc_weak_tuned.toml"  # beside the original
    tuned = validate(__import__("tomllib").loads(tuned_file.read_text()))
    gain = next(m for m in tuned.moves if m.name == "track").gains.force_gain_per_s
    assert gain == pytest.approx(summary["best_params"]["moves.track.gains.force_gain_per_s"])
    assert gain > 2.0
    assert "tune.html" in text and (out / "tune.html").read_text().count("base64,") == 2
