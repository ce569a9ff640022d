"""Paths are given the way a user types them: relative to the folder the command runs in.

Every path the CLI takes (scene, --out, sweep file, --from) is made absolute where it is taken;
FreeFEM, which runs inside a run's raw/ folder, only ever receives absolute paths. A file FreeFEM
cannot open in the output folder is named as an output-path problem, not as a broken installation.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from conftest import REPO, SMALL_SCENE
from hygromorph.freefem import diagnose

CLI = [str(Path(sys.executable).parent / "hygromorph")]  # the console script, as a user runs it


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd)


def converged_with_files(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True, summary.get("error")
    for name in ("history.csv", "midline.csv", "shape.vtu", "log.txt"):
        assert (out / name).stat().st_size > 0, name
    return summary


def freefem_arguments_in(log: Path) -> list[str]:
    """The FreeFEM command line, as the driver wrote it at the top of log.txt."""
    return log.read_text().splitlines()[0].removeprefix("# ").split()


@pytest.mark.cost(8)
def test_run_from_the_repository_root_with_a_relative_out_converges_and_writes_its_files():
    relative = f"results/.test-relative-out-{uuid.uuid4().hex[:8]}"
    try:
        proc = cli("run", "cases/fig3b.toml", "--out", relative, "--quality", "draft", "--quiet",
                   "--set", "geometry.length=0.01", cwd=REPO)
        assert proc.returncode == 0, proc.stderr
        converged_with_files(REPO / relative)
        args = freefem_arguments_in(REPO / relative / "log.txt")
        files = [args[i + 1] for i, flag in enumerate(args[:-1]) if flag in ("-hm_mesh_file", "-hm_output_dir")]
        assert files and all(Path(f).is_absolute() for f in files), files
    finally:
        shutil.rmtree(REPO / relative, ignore_errors=True)


@pytest.mark.cost(8)
def test_run_from_another_folder_with_a_relative_scene_path_converges(tmp_path):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "small.toml").write_text(SMALL_SCENE)
    work = tmp_path / "elsewhere"
    work.mkdir()
    proc = cli("run", "../scenes/small.toml", "--out", "out", "--quiet", cwd=work)
    assert proc.returncode == 0, proc.stderr
    summary = converged_with_files(work / "out")
    assert summary["scene"] == "small"


def test_bad_input_stops_before_the_default_output_folder_is_made(tmp_path):
    (tmp_path / "s.toml").write_text('name = "s"\n[geometry]\nlength = -1.0\n')
    proc = cli("run", "s.toml", cwd=tmp_path)
    assert proc.returncode == 2 and "geometry.length" in proc.stderr
    assert not (tmp_path / "results").exists()


def test_a_missing_scene_file_is_named_with_its_absolute_path(tmp_path):
    proc = cli("run", "no-such-scene.toml", cwd=tmp_path)
    assert proc.returncode == 2
    assert str(tmp_path / "no-such-scene.toml") in proc.stderr and "not found" in proc.stderr


def test_a_file_freefem_cannot_open_in_the_output_folder_is_an_output_path_problem():
    log = "some output\n Error opening file results/fig3b/raw/params.csv\nExec error : Error opening file\n"
    message = diagnose(log, 1)
    assert "results/fig3b/raw/params.csv" in message and "output folder" in message and "--out" in message
    assert "edp" not in message and "complete" not in message


def test_only_a_missing_script_or_include_points_at_the_installation():
    log = ("\tline number :3, hm_forms.idp\nerror Compile error : lex: Error input opening file \n"
           "\tline number :3, hm_forms.idp\n code = 1 mpirank: 0\n")
    message = diagnose(log, 1)
    assert "hm_forms.idp" in message and "edp" in message and "complete" in message
