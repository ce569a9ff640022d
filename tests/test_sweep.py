"""Sweeps: every point checked before launch, run once, resumable after a kill, tabulated with units.

The points are a 10 mm x 1 mm small-mismatch bend (target lambda_par = 1.001 along x) on a
4 x 2 x (1 + 1) P2 mesh: one to two seconds each.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from conftest import REPO, freefem_processes
from hygromorph.schema import SceneError
from hygromorph.sweep import FolderLock, expand, expand_range, recover_point, staging_folder

BASE = """
name = "bend"
[geometry]
length = 0.01
width = 0.001
[layers.top]
fiber_angle = 0.0
[load]
kind = "target"
lambda_par = 1.001
lambda_perp = 1.0
[solver]
start = "path"  # on the load path: solver.max_steps = 2 then stops the points that bend most
[mesh]
quality = "custom"
elements_length = 4
elements_width = 2
order = 2
"""
# 2 x 2 points: the product of [vary] with the rows of [zip]; solver.max_steps = 2 cannot reach the
# full load, so the 90 deg points fail (and are recorded) while the others converge.
SWEEP = """
base = "bend.toml"
[vary]
"load.lambda_par" = [1.001, 1.002]
[zip]
"layers.top.fiber_angle" = [0.0, 90.0]
"solver.max_steps" = [400, 2]
"""


def hygromorph(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hygromorph", *args], capture_output=True, text=True, cwd=REPO,
                          **kwargs)


def write_sweep(folder: Path, sweep: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "bend.toml").write_text(BASE)
    (folder / "sweep.toml").write_text(sweep)
    return folder / "sweep.toml"


def summary_mtimes(out: Path) -> dict[str, int]:
    return {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/summary.json")}


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    sweep = write_sweep(tmp, SWEEP)
    proc = hygromorph("sweep", str(sweep), "--out", str(tmp / "out"), "--jobs", "2", "--no-pictures")
    return sweep, tmp / "out", proc


# ---------------------------------------------------------------- expansion of the sweep file


def test_range_includes_stop_when_it_lands_on_the_grid():
    assert expand_range("k", {"start": 0.0, "stop": 90.0, "step": 15.0}) == [0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0]
    assert expand_range("k", {"start": 0.0, "stop": 0.3, "step": 0.1}) == [0.0, 0.1, 0.2, 0.3]  # despite round-off
    assert expand_range("k", {"start": 0.0, "stop": 1.0, "step": 0.3}) == [0.0, 0.3, 0.6, 0.9]  # 1.0 is off the grid
    assert expand_range("k", {"start": -30.0, "stop": -350.0, "step": -160.0}) == [-30.0, -190.0, -350.0]
    integers = expand_range("k", {"start": 10, "stop": 40, "step": 10})
    assert integers == [10, 20, 30, 40] and all(isinstance(v, int) for v in integers)


def test_range_without_a_step_towards_stop_names_the_key():
    for spec in ({"start": 0.0, "stop": 90.0, "step": 0.0}, {"start": 0.0, "stop": 90.0, "step": -5.0}):
        with pytest.raises(SceneError) as err:
            expand_range("vary.layers.top.fiber_angle", spec)
        assert err.value.key == "vary.layers.top.fiber_angle.step"
    with pytest.raises(SceneError, match="missing: step"):
        expand_range("vary.x", {"start": 0.0, "stop": 1.0})


def test_vary_is_a_cartesian_product_and_zip_rows_go_together():
    keys, combos = expand({"a.x": [1, 2], "a.y": {"start": 0.0, "stop": 1.0, "step": 0.5}}, {"b.u": [5, 6], "b.v": [7, 8]})
    assert keys == ["a.x", "a.y", "b.u", "b.v"]
    assert len(combos) == 2 * 3 * 2
    assert all((c["b.u"], c["b.v"]) in ((5, 7), (6, 8)) for c in combos)
    assert {(c["a.x"], c["a.y"]) for c in combos} == {(x, y) for x in (1, 2) for y in (0.0, 0.5, 1.0)}


def test_unquoted_dotted_keys_read_as_nested_tables_mean_the_same():
    assert expand({"layers": {"top": {"fiber_angle": {"start": 0.0, "stop": 10.0, "step": 5.0}}}}) == (
        ["layers.top.fiber_angle"], [{"layers.top.fiber_angle": v} for v in (0.0, 5.0, 10.0)])


def test_zip_lists_of_different_lengths_are_an_error_naming_the_keys():
    with pytest.raises(SceneError) as err:
        expand({}, {"geometry.width": [0.001, 0.002], "layers.top.fiber_angle": [0.0, 45.0, 90.0]})
    assert err.value.key == "zip"
    assert "geometry.width has 2" in str(err.value) and "layers.top.fiber_angle has 3" in str(err.value)
    with pytest.raises(SceneError, match="both"):
        expand({"a.x": [1]}, {"a.x": [1]})
    with pytest.raises(SceneError, match="nothing is varied"):
        expand({}, {})


# ---------------------------------------------------------------- input checked before launch


def test_bad_key_or_value_at_any_point_exits_2_and_launches_nothing(tmp_path):
    for name, vary, key in (("typo", '"layers.top.fiber_angel" = [0.0, 45.0]', "layers.top.fiber_angel"),
                            ("range", '"layers.top.fiber_angle" = [0.0, 45.0, 400.0]', "layers.top.fiber_angle")):
        sweep = write_sweep(tmp_path / name, f'base = "bend.toml"\n[vary]\n{vary}\n')
        out = tmp_path / name / "out"
        proc = hygromorph("sweep", str(sweep), "--out", str(out))
        assert proc.returncode == 2, proc.stderr
        assert key in proc.stderr
        assert not out.exists() or not any(p.is_dir() for p in out.iterdir())


def test_a_folder_in_use_by_another_sweep_is_refused(tmp_path):
    sweep = write_sweep(tmp_path, 'base = "bend.toml"\n[vary]\n"layers.top.fiber_angle" = [0.0]\n')
    out = tmp_path / "out"
    out.mkdir()
    with FolderLock(out):
        proc = hygromorph("sweep", str(sweep), "--out", str(out))
    assert proc.returncode == 1 and "another sweep is running" in proc.stderr
    assert not (out / "sweep.json").exists()


# ---------------------------------------------------------------- running, resuming, tables


def test_sweep_writes_one_row_per_point_with_si_columns(swept):
    _, out, proc = swept
    assert proc.returncode == 3, proc.stderr  # some points failed (exit code of a non-converged run)
    table = pd.read_csv(out / "table.csv")
    assert len(table) == 4 and len(list(out.glob("*/summary.json"))) == 4
    assert list(table.columns[:3]) == ["load.lambda_par", "layers.top.fiber_angle", "solver.max_steps"]
    for column in ("tip_ux_m", "tip_uy_m", "tip_uz_m", "curvature_k1_per_m", "curvature_k2_per_m", "twist_per_m",
                   "helix_radius_m", "helix_pitch_m", "dofs", "newton_iterations", "wall_s", "peak_rss_bytes",
                   "converged", "error", "folder"):
        assert column in table.columns, column
    done = table[table["converged"]]
    assert sorted(zip(done["load.lambda_par"], done["layers.top.fiber_angle"])) == [(1.001, 0.0), (1.002, 0.0)]
    # the bend: curvature grows with the mismatch (roughly twice for twice lambda_par - 1), no twist
    k = done.set_index("load.lambda_par")["curvature_k1_per_m"]
    assert k[1.002] / k[1.001] == pytest.approx(2.0, rel=0.01)
    assert (done["twist_per_m"].abs() < 1e-3 * done["curvature_k1_per_m"]).all()
    assert (done["dofs"] > 0).all() and (done["wall_s"] > 0).all()
    assert (out / "table.png").stat().st_size > 0
    assert "sweep: 0 done, 0 failed, 4 remaining" in proc.stderr and "2 done, 2 failed, 0 remaining" in proc.stderr
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["keys"] == ["load.lambda_par", "layers.top.fiber_angle", "solver.max_steps"]


def test_failed_point_is_recorded_with_its_error_and_the_others_complete(swept):
    _, out, proc = swept
    table = pd.read_csv(out / "table.csv", keep_default_na=False)
    failed = table[table["converged"] == False]  # noqa: E712  (a column of booleans read from CSV)
    assert len(failed) == 2 and set(failed["solver.max_steps"]) == {2}
    assert all("max_steps" in e for e in failed["error"])
    assert (table[table["converged"] == True]["error"] == "").all()  # noqa: E712
    assert "2 failed" in proc.stdout


def test_rerun_recomputes_nothing_and_force_recomputes_every_point(swept):
    sweep, out, _ = swept
    before = summary_mtimes(out)
    walls = {p.parent.name: json.loads(p.read_text())["wall_s"] for p in out.glob("*/summary.json")}
    proc = hygromorph("sweep", str(sweep), "--out", str(out), "--jobs", "2", "--no-pictures")
    assert proc.returncode == 3 and summary_mtimes(out) == before
    assert "sweep: 2 done, 2 failed, 0 remaining" in proc.stderr  # reused at once
    table = pd.read_csv(out / "table.csv")
    proc = hygromorph("sweep", str(sweep), "--out", str(out), "--jobs", "2", "--no-pictures", "--force")
    assert proc.returncode == 3, proc.stderr
    assert "sweep: 0 done, 0 failed, 4 remaining" in proc.stderr
    after = summary_mtimes(out)
    assert after.keys() == before.keys() and all(after[f] != before[f] for f in before)  # converged ones too
    assert all(json.loads((out / f / "summary.json").read_text())["wall_s"] != walls[f] for f in before)
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [".lock"]  # no staging left
    again = pd.read_csv(out / "table.csv")
    assert list(again["folder"]) == list(table["folder"]) and list(again["converged"]) == list(table["converged"])
    assert again["curvature_k1_per_m"].tolist() == table["curvature_k1_per_m"].tolist()


def test_a_forced_rerun_killed_mid_swap_is_repaired_to_one_complete_folder(tmp_path):
    """The swap renames <hash> to .<hash>.old, then .<hash>.rerun to <hash>: a kill between the two
    leaves the previous results set aside, which the next sweep puts back."""
    folder = tmp_path / "abc"
    retired, staging = tmp_path / ".abc.old", staging_folder(folder)
    retired.mkdir()
    (retired / "summary.json").write_text("previous")
    staging.mkdir()
    (staging / "summary.json").write_text("half")
    recover_point(folder)
    assert (folder / "summary.json").read_text() == "previous" and not retired.exists() and not staging.exists()
    retired.mkdir()  # killed after the second rename: the new results stay, the old ones go
    recover_point(folder)
    assert (folder / "summary.json").read_text() == "previous" and not retired.exists()


def test_table_command_rebuilds_an_identical_table(swept):
    _, out, _ = swept
    original = (out / "table.csv").read_bytes()
    (out / "table.csv").unlink()
    proc = hygromorph("table", str(out))
    assert proc.returncode == 0, proc.stderr
    assert (out / "table.csv").read_bytes() == original




@pytest.mark.cost(70)  # CPU s (16 Dec), for the order of make check's queue
def test_sigterm_stops_a_sweep_cleanly_and_rerunning_resumes_it(tmp_path):
    """SIGTERM while the second point's FreeFEM runs: it is killed, the first point is kept, the rerun completes."""
    sweep = write_sweep(tmp_path, 'base = "bend.toml"\n[vary]\n"layers.top.fiber_angle" = [0.0, 45.0, 90.0]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hygromorph", "sweep", str(sweep), "--out", str(out), "--jobs", "1", "--no-pictures",
           "--set", "geometry.length=0.02", "--set", "mesh.elements_length=48"]  # seconds per point: caught mid-run
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    finished: dict[str, int] = {}
    while time.monotonic() < deadline and proc.poll() is None:
        finished = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("*/summary.json")
                    if json.loads(p.read_text()).get("converged")}
        if finished and freefem_processes(str(out)):
            break
        time.sleep(0.05)
    assert proc.poll() is None and len(finished) == 1, "the sweep was not caught running its second point"
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "rerun the same command to resume" in stderr
    assert freefem_processes(str(out)) == []  # the running point's FreeFEM was killed with it
    summaries = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/summary.json")}
    assert sorted(s["error"] or "" for s in summaries.values()) == ["", "interrupted by SIGTERM"]
    assert len(pd.read_csv(out / "table.csv")) == 1  # the table of what is done

    resumed = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    table = pd.read_csv(out / "table.csv")
    assert len(table) == 3 and table["converged"].all()
    assert {f: (out / f / "summary.json").stat().st_mtime_ns for f in finished} == finished

    # SIGTERM during a forced rerun: every point stays complete (previous or new results, never half)
    complete = {p.parent.name: p.read_text() for p in out.glob("*/summary.json")}
    forced = subprocess.Popen([*cmd, "--force"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and forced.poll() is None and not freefem_processes(str(out)):
        time.sleep(0.05)
    assert forced.poll() is None, "the forced rerun was not caught running a point"
    forced.send_signal(signal.SIGTERM)
    _, stderr = forced.communicate(timeout=60)
    assert forced.returncode == 128 + signal.SIGTERM, stderr
    summaries = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/summary.json")}
    assert summaries.keys() == complete.keys() and all(s["converged"] for s in summaries.values())
    assert any((out / f / "summary.json").read_text() == text for f, text in complete.items())  # not all redone
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [".lock"]
    assert len(pd.read_csv(out / "table.csv")) == 3
