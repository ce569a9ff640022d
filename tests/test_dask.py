"""Sweeps on a Dask cluster (--dask ADDRESS): a two-worker LocalCluster on loopback.

The same tiny points as tests/test_sweep.py (10 mm x 1 mm bend on a 4 x 2 x (1 + 1) P2 mesh,
one to two seconds each): the table of a --dask sweep equals that of a --jobs 2 sweep, every
point says which worker ran it, reruns reuse the points and --force recomputes them, an
unreachable scheduler is refused at once, and SIGTERM to the driver stops the running points
and cancels the queued ones, keeping the finished ones.
"""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import pandas as pd
import pytest

from conftest import REPO, freefem_processes
from hygromorph.cli import main
from test_sweep import hygromorph, summary_mtimes, write_sweep

# one point converges, the other cannot reach the full load in 2 steps and is recorded as failed
SWEEP = """
base = "bend.toml"
[zip]
"layers.top.fiber_angle" = [0.0, 90.0]
"solver.max_steps" = [400, 2]
"""
VARYING = ["wall_s", "cpu_s", "peak_rss_bytes", "host"]  # differ from run to run


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    # no dashboard; the scheduler's own HTTP server (health checks) on a free port rather than 8787
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", scheduler_port=0,
                      dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster:
        yield cluster


@pytest.mark.cost(50)  # CPU s of the module's cluster tests (16 Dec)
def test_dask_sweep_runs_on_the_workers_and_gives_the_table_of_a_local_sweep(cluster, tmp_path):
    sweep = write_sweep(tmp_path, SWEEP)
    on_dask = hygromorph("sweep", str(sweep), "--out", str(tmp_path / "dask"), "--dask", cluster.scheduler_address,
                         "--no-pictures")
    local = hygromorph("sweep", str(sweep), "--out", str(tmp_path / "local"), "--jobs", "2", "--no-pictures")
    for proc in (on_dask, local):
        assert proc.returncode == 3, proc.stderr  # one point failed
        assert "sweep: 0 done, 0 failed, 2 remaining" in proc.stderr and "1 done, 1 failed, 0 remaining" in proc.stderr
    workers = set(cluster.scheduler_info["workers"])
    ran_on = {p.parent.name: json.loads(p.read_text())["worker"] for p in (tmp_path / "dask").glob("*/point.json")}
    assert len(ran_on) == 2 and set(ran_on.values()) <= workers  # not silently run by the driver
    assert {json.loads(p.read_text())["worker"] for p in (tmp_path / "local").glob("*/point.json")} == {""}
    tables = [pd.read_csv(tmp_path / name / "table.csv", keep_default_na=False) for name in ("dask", "local")]
    assert list(tables[0].columns) == list(tables[1].columns) and len(tables[0]) == 2
    pd.testing.assert_frame_equal(tables[0].drop(columns=VARYING), tables[1].drop(columns=VARYING))
    failed = tables[0][tables[0]["converged"] == False]  # noqa: E712
    assert len(failed) == 1 and "max_steps" in failed["error"].iloc[0]

    # the same caching rules as local sweeps: a rerun reuses every point, --force recomputes them all
    before = summary_mtimes(tmp_path / "dask")
    again = hygromorph("sweep", str(sweep), "--out", str(tmp_path / "dask"), "--dask", cluster.scheduler_address,
                       "--no-pictures")
    assert again.returncode == 3 and summary_mtimes(tmp_path / "dask") == before
    forced = hygromorph("sweep", str(sweep), "--out", str(tmp_path / "dask"), "--dask", cluster.scheduler_address,
                        "--no-pictures", "--force")
    assert forced.returncode == 3, forced.stderr
    after = summary_mtimes(tmp_path / "dask")
    assert after.keys() == before.keys() and all(after[f] != before[f] for f in before)
    assert sorted(p.name for p in (tmp_path / "dask").iterdir() if p.name.startswith(".")) == [".lock"]
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "dask" / "table.csv", keep_default_na=False).drop(columns=VARYING),
                                  tables[1].drop(columns=VARYING))


def test_unreachable_scheduler_or_jobs_with_dask_is_exit_2_and_launches_nothing(tmp_path, capsys):
    sweep = write_sweep(tmp_path, SWEEP)
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    start = time.monotonic()
    assert main(["sweep", str(sweep), "--out", str(out), "--dask", f"tcp://127.0.0.1:{port}"]) == 2
    assert time.monotonic() - start < 10
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--dask" in lines[0] and f"127.0.0.1:{port}" in lines[0], lines
    assert not out.exists()
    assert main(["sweep", str(sweep), "--out", str(out), "--dask", f"tcp://127.0.0.1:{port}", "--jobs", "2"]) == 2
    err = capsys.readouterr().err
    assert "--jobs" in err and "--dask" in err
    assert not out.exists()


def test_sigterm_stops_the_running_points_and_cancels_the_queued_ones(cluster, tmp_path):
    sweep = write_sweep(tmp_path, 'base = "bend.toml"\n[vary]\n"layers.top.fiber_angle" = [0.0, 15.0, 30.0, 45.0, 60.0]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hygromorph", "sweep", str(sweep), "--out", str(out), "--dask", cluster.scheduler_address,
           "--no-pictures", "--set", "geometry.length=0.02", "--set", "mesh.elements_length=12"]  # seconds per point
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None and not freefem_processes(str(out)):
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep was not caught running a point"
    finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/summary.json")
                if json.loads(p.read_text()).get("converged")}
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "rerun the same command to resume" in stderr
    time.sleep(0.5)
    assert freefem_processes(str(out)) == []  # the workers stopped their FreeFEM
    summaries = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/summary.json")}
    errors = {name: s["error"] for name, s in summaries.items() if not s["converged"]}
    assert all(error == "interrupted by SIGTERM" for error in errors.values()), errors
    assert len(summaries) < 5 and "not run" in stdout  # the queued points were cancelled, not run
    assert {f: (out / f / "summary.json").stat().st_mtime_ns for f in finished} == finished
