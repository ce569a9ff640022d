"""The Python API: Scene, run, Result, load_result and sweep, on the same code paths as the CLI.

Runs use the 10 mm strip of conftest.SMALL_SCENE (a second or two each). The README's worked
example itself is run as written by tests/test_readme.py.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import pandas as pd
import pytest

import hygromorph
from conftest import SMALL_SCENE

CLI = [str(Path(sys.executable).parent / "hygromorph")]

def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture
def small_file(tmp_path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL_SCENE)
    return path


@pytest.fixture(scope="module")
def small_result(tmp_path_factory) -> hygromorph.Result:
    tmp = tmp_path_factory.mktemp("api_small")
    (tmp / "small.toml").write_text(SMALL_SCENE)
    return hygromorph.run(hygromorph.Scene.load(tmp / "small.toml"), out=tmp / "out")


# ---------------------------------------------------------------- Scene


def test_scene_load_reads_the_file_and_names_the_scene_after_it(small_file):
    scene = hygromorph.Scene.load(small_file)
    assert scene.name == "small" and scene.source == small_file
    assert scene.data["geometry"]["length"] == 0.01


def test_scene_set_returns_a_new_scene_and_leaves_the_old_one(small_file):
    scene = hygromorph.Scene.load(small_file)
    turned = scene.set("layers.top.fiber_angle", 30).set("solver.max_steps", 50)
    assert turned is not scene
    assert turned.resolved["layers"]["top"]["fiber_angle"] == 30.0 and turned.resolved["solver"]["max_steps"] == 50
    assert scene.data["layers"]["top"]["fiber_angle"] == 45.0 and "solver" not in scene.data
    with pytest.raises(AttributeError):
        scene.data = {}  # type: ignore[misc]  # frozen


def test_scene_resolved_fills_every_value_and_is_a_fresh_dict_each_time(small_file):
    scene = hygromorph.Scene.load(small_file)
    resolved = scene.resolved
    assert resolved["geometry"]["length"] == 0.01 and "thickness_top" in resolved["geometry"]
    resolved["geometry"]["length"] = 1.0
    assert scene.resolved["geometry"]["length"] == 0.01


def test_scene_from_dict_copies_its_argument_and_to_toml_round_trips(tmp_path):
    data = {"name": "d", "geometry": {"length": 0.01}}
    scene = hygromorph.Scene.from_dict(data)
    data["geometry"]["length"] = 5.0
    assert scene.data["geometry"]["length"] == 0.01
    (tmp_path / "d.toml").write_text(scene.to_toml())
    assert hygromorph.Scene.load(tmp_path / "d.toml").resolved == scene.resolved
    assert tomllib.loads(scene.to_toml(resolved=True)) == scene.resolved, "every value, as run.py writes scene.toml"


def test_a_bad_key_raises_scene_error_with_the_message_the_cli_prints(small_file):
    bad = hygromorph.Scene.load(small_file).set("geometry.lenght", 0.02)
    with pytest.raises(hygromorph.SceneError) as err:
        bad.resolved
    assert isinstance(err.value, hygromorph.HygromorphError)
    proc = cli("run", str(small_file), "--set", "geometry.lenght=0.02", cwd=small_file.parent)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"hygromorph: error in scene: {err.value}"
    with pytest.raises(hygromorph.SceneError, match="did you mean 'length'"):
        hygromorph.run(bad, out=small_file.parent / "never")
    assert not (small_file.parent / "never").exists(), "bad input launches nothing"


def test_a_missing_scene_file_raises_scene_error_naming_its_absolute_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(hygromorph.SceneError, match=str(tmp_path / "nope.toml")):
        hygromorph.Scene.load("nope.toml")


# ---------------------------------------------------------------- run and Result


@pytest.mark.cost(3)
def test_run_returns_a_result_with_summary_tables_mesh_and_picture(small_result):
    r = small_result
    assert r.converged and r.summary["converged"] is True and r.summary["scene"] == "small"
    assert r.summary["units"]["helix_pitch"] == "m" and r.summary["helix_pitch"] > 0
    assert {"X", "k1", "k2", "tau"} <= set(r.midline.columns) and r.midline["X"].iloc[-1] == pytest.approx(0.01)
    assert r.history["load_fraction"].iloc[-1] == pytest.approx(1.0)
    assert len(r.newton) >= len(r.history)
    assert "displacement" in r.mesh.point_data
    assert r.picture == r.folder / "shape.png" and r.picture.stat().st_size > 0
    assert r.scene["geometry"]["length"] == 0.01 and r.scene["name"] == "small"


@pytest.mark.cost(3)
def test_run_takes_a_relative_out_and_a_relative_scene_path_against_the_working_folder(tmp_path, monkeypatch):
    (tmp_path / "small.toml").write_text(SMALL_SCENE)
    monkeypatch.chdir(tmp_path)
    result = hygromorph.run("small.toml", out="runs/small", render=False)
    assert result.folder == tmp_path / "runs" / "small" and result.converged
    assert result.picture is None
    log = (result.folder / "log.txt").read_text().splitlines()[0].split()
    files = [log[i + 1] for i, flag in enumerate(log[:-1]) if flag in ("-hm_mesh_file", "-hm_output_dir")]
    assert files and all(Path(f).is_absolute() for f in files), "FreeFEM gets absolute paths"


@pytest.mark.cost(8)
def test_run_defaults_out_to_results_slash_the_scene_name_and_takes_a_dict_and_a_quality(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    data = {"name": "tiny", "geometry": {"length": 0.01, "width": 0.002}}
    result = hygromorph.run(data, quality="draft", render=False)
    assert result.folder == tmp_path / "results" / "tiny" and result.converged
    assert result.scene["mesh"]["quality"] == "draft"


@pytest.mark.cost(3)
def test_load_result_reads_back_the_same_values(small_result):
    again = hygromorph.load_result(small_result.folder)
    assert again.summary == small_result.summary and again.converged
    pd.testing.assert_frame_equal(again.midline, small_result.midline)
    pd.testing.assert_frame_equal(again.history, small_result.history)


def test_load_result_of_a_folder_without_a_run_raises_the_message_show_prints(tmp_path):
    with pytest.raises(hygromorph.HygromorphError) as err:
        hygromorph.load_result(tmp_path)
    proc = cli("show", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"hygromorph: error: {err.value}"


@pytest.mark.cost(4)
def test_a_run_that_does_not_converge_raises_not_converged_carrying_what_was_computed(small_file):
    # solver.max_steps = 1 stops the load continuation at load fraction 0.01: the CLI exits 3
    scene = hygromorph.Scene.load(small_file).set("solver.max_steps", 1).set("solver.start", "path")
    with pytest.raises(hygromorph.NotConverged) as err:
        hygromorph.run(scene, out=small_file.parent / "api")
    result = err.value.result
    assert isinstance(err.value, hygromorph.HygromorphError) and not result.converged
    assert result.summary["error"] in str(err.value) and "solver.max_steps" in str(err.value)
    assert result.summary["load_fraction"] < 1 and len(result.history) >= 1
    proc = cli("run", str(small_file), "--set", "solver.max_steps=1", "--set", 'solver.start="path"', "--out", "cli",
               "--quiet", cwd=small_file.parent)
    assert proc.returncode == 3
    assert proc.stderr.strip() == f"hygromorph: error: {str(err.value).replace('/api/', '/cli/')}"


@pytest.mark.cost(3)
def test_a_signal_during_the_run_raises_interrupted_carrying_what_was_computed(small_file):
    def stop_at_the_first_line(_line: str) -> None:
        os.kill(os.getpid(), signal.SIGINT)  # inside FreeFEM: run_script stops it

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(hygromorph.Interrupted) as err:
        hygromorph.run(small_file, out=small_file.parent / "out", progress=stop_at_the_first_line)
    assert err.value.signal == "SIGINT" and str(err.value).startswith("interrupted by SIGINT")
    assert err.value.result is not None and err.value.result.summary["converged"] is False
    assert signal.getsignal(signal.SIGINT) is before, "the previous handler is back"


def test_a_signal_outside_freefem_is_recorded_as_interrupted_like_the_cli_does(small_file, monkeypatch):
    def meshing_stopped(*_args, **_kwargs):
        os.kill(os.getpid(), signal.SIGTERM)  # while meshing: the run's own handler takes it
        raise AssertionError("not reached")

    monkeypatch.setattr(sys.modules["hygromorph.run"], "mesh_arguments", meshing_stopped)
    with pytest.raises(hygromorph.Interrupted) as err:
        hygromorph.run(small_file, out=small_file.parent / "out")
    assert err.value.signal == "SIGTERM"
    assert err.value.result.summary["error"] == "interrupted by SIGTERM"
    assert json.loads((small_file.parent / "out" / "summary.json").read_text())["error"] == "interrupted by SIGTERM"


def test_result_names_a_file_the_run_did_not_write(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps({"converged": False, "error": "running"}))
    result = hygromorph.load_result(tmp_path)
    assert not result.converged and result.picture is None
    with pytest.raises(hygromorph.HygromorphError, match="midline.csv not written"):
        result.midline


# ---------------------------------------------------------------- sweep


SWEEP = """
base = "small.toml"
[zip]
"layers.top.fiber_angle" = [45.0, 0.0]
"solver.max_steps" = [400, 1]
"solver.start" = ["path", "path"]
"""


@pytest.mark.cost(4)
def test_sweep_returns_a_dataframe_with_one_row_per_point_failed_ones_included_and_reuses_them(small_file):
    (small_file.parent / "sweep.toml").write_text(SWEEP)
    out = small_file.parent / "sweep"
    table = hygromorph.sweep(small_file.parent / "sweep.toml", out, jobs=2, render=False)
    assert isinstance(table, pd.DataFrame) and len(table) == 2
    assert list(table["layers.top.fiber_angle"]) == [45.0, 0.0]
    assert list(table["converged"]) == [True, False] and "solver.max_steps" in table["error"].iloc[1]
    assert list(pd.read_csv(out / "table.csv")["folder"]) == list(table["folder"]), "the table is table.csv"
    stamps = {f: (out / f / "summary.json").stat().st_mtime_ns for f in table["folder"]}
    again = hygromorph.sweep(small_file.parent / "sweep.toml", out, overrides={}, render=False)
    assert {f: (out / f / "summary.json").stat().st_mtime_ns for f in again["folder"]} == stamps, "cached"
    pd.testing.assert_frame_equal(again, table)


def test_sweep_rejects_bad_arguments_with_the_cli_message(small_file):
    (small_file.parent / "sweep.toml").write_text(SWEEP)
    with pytest.raises(hygromorph.SceneError) as err:
        hygromorph.sweep(small_file.parent / "sweep.toml", small_file.parent / "o", jobs=0)
    proc = cli("sweep", "sweep.toml", "--out", "o", "--jobs", "0", cwd=small_file.parent)
    assert proc.returncode == 2 and proc.stderr.strip() == f"hygromorph: error in scene: {err.value}"
    with pytest.raises(hygromorph.SceneError, match="mesh.quality"):
        hygromorph.sweep(small_file.parent / "sweep.toml", small_file.parent / "o", overrides=['mesh.quality="rough"'])


# ---------------------------------------------------------------- the package


def test_the_package_exports_the_api_and_every_error_derives_from_one_base():
    from hygromorph.sweep import ClusterError, SweepError

    for name in ("Scene", "Result", "run", "sweep", "load_result", "HygromorphError", "SceneError", "FreeFemError",
                 "OutputError", "NotConverged", "Interrupted", "__version__"):
        assert name in hygromorph.__all__ and hasattr(hygromorph, name), name
    assert callable(hygromorph.run) and callable(hygromorph.sweep), "the functions, not the submodules"
    for error in (hygromorph.SceneError, hygromorph.FreeFemError, hygromorph.OutputError, SweepError, ClusterError,
                  hygromorph.NotConverged, hygromorph.Interrupted):
        assert issubclass(error, hygromorph.HygromorphError), error
    assert issubclass(hygromorph.FreeFemError, RuntimeError) and issubclass(hygromorph.OutputError, RuntimeError)


def test_importing_the_package_loads_neither_meshio_nor_matplotlib_nor_gmsh():
    code = "import sys, hygromorph; print(sorted(m for m in ('meshio', 'matplotlib', 'gmsh', 'distributed') if m in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"

