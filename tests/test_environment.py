"""A broken environment is one line saying what to change, exit code 1, no traceback, nothing half-written.

FreeFem++ or a plugin missing and an output folder that cannot be written are refused before any
solve is launched; a full disk names the file it could not write and keeps the previous one; a run
stopped by SIGTERM or whose FreeFEM crashes keeps what it computed with "converged": false.
Only the last two solve anything (a small strip, stopped after its first load step).
"""
from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from conftest import REPO, SMALL_SCENE, freefem_processes
from hygromorph import cli, outdir
from hygromorph.freefem import diagnose, linear_solver_failure, required_plugins

EXIT_ENVIRONMENT = 1

SMALL = SMALL_SCENE
# about 12 load steps in 5 s after FreeFEM starts: long enough to be caught after its first step
SLOW = SMALL.replace("length = 0.01", "length = 0.02").replace("elements_length = 6", "elements_length = 16")


def hygromorph(*args: str, env: dict | None = None, drop: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if k not in drop}
    return subprocess.run([sys.executable, "-m", "hygromorph", *args], capture_output=True, text=True,
                          env={**environment, **(env or {})}, cwd=REPO, timeout=120)


def one_error_line(stderr: str) -> str:
    """The single line a broken environment prints (no traceback, nothing else)."""
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("hygromorph: error: "), stderr
    return lines[0]


@pytest.fixture
def scene(tmp_path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


# ---------------------------------------------------------------- 1. FreeFem++ missing


@pytest.mark.parametrize("how", ["not on PATH", "HYGROMORPH_FREEFEM names no file"])
def test_missing_freefem_says_how_to_install_it_or_where_to_point(tmp_path, scene, how):
    (tmp_path / "empty-bin").mkdir()
    env = ({"PATH": str(tmp_path / "empty-bin")} if how == "not on PATH"
           else {"HYGROMORPH_FREEFEM": str(tmp_path / "nowhere" / "FreeFem++")})
    out = tmp_path / "out"
    proc = hygromorph("run", str(scene), "--out", str(out), "--quiet", env=env, drop=("HYGROMORPH_FREEFEM",))
    line = one_error_line(proc.stderr)
    assert proc.returncode == EXIT_ENVIRONMENT
    assert "FreeFem++ not found" in line and "make setup" in line and "freefem++ libfreefem++" in line
    assert "HYGROMORPH_FREEFEM=/path/to/FreeFem++" in line
    if how == "not on PATH":
        assert "on PATH" in line
    else:
        assert str(tmp_path / "nowhere" / "FreeFem++") in line
    assert not out.exists()  # checked before anything was written


# ---------------------------------------------------------------- 2. a plugin that does not load


def test_a_plugin_that_does_not_load_is_named_with_the_folders_searched(tmp_path, scene):
    """A real FreeFem++ with FF_LOADPATH pointing to an empty folder: its "Load error" is read."""
    plugins = tmp_path / "no-plugins"
    plugins.mkdir()
    out = tmp_path / "out"
    proc = hygromorph("run", str(scene), "--out", str(out), "--quiet", env={"FF_LOADPATH": str(plugins)})
    line = one_error_line(proc.stderr)
    assert proc.returncode == EXIT_ENVIRONMENT
    assert "FreeFEM could not load the plugin " in line
    name = line.split("could not load the plugin ")[1].split()[0]
    assert name in required_plugins(("steady.edp",)) and f"{name}.so" in line
    assert "looked in" in line and str(plugins) in line
    assert "install libfreefem++" in line and "set FF_LOADPATH" in line
    assert not out.exists()


# ---------------------------------------------------------------- 3. an output folder that cannot be written


def _unwritable_folder(tmp_path: Path) -> Path:
    """An existing folder nobody here can create a file in: chmod for a user; for root, who writes
    through permissions (and passes os.access), a sysfs folder."""
    if os.geteuid() != 0:
        folder = tmp_path / "read-only"
        folder.mkdir()
        folder.chmod(0o555)
        candidates = [folder]
    else:
        candidates = [Path("/sys"), Path("/sys/fs")]
    for folder in candidates:
        try:
            fd, probe = tempfile.mkstemp(dir=folder)
        except OSError as err:
            if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
                return folder
            continue
        os.close(fd)
        os.unlink(probe)
    pytest.skip("no folder that cannot be written into on this machine")


@pytest.mark.parametrize("command", ["run", "sweep", "accuracy", "figures"])
def test_an_output_folder_that_cannot_be_written_is_refused_before_anything_runs(tmp_path, scene, command):
    folder = _unwritable_folder(tmp_path)
    (tmp_path / "sweep.toml").write_text('base = "small.toml"\n[vary]\n"layers.top.fiber_angle" = [0.0, 45.0]\n')
    args = {"run": ["run", str(scene), "--quiet"], "sweep": ["sweep", str(tmp_path / "sweep.toml"), "--quiet"],
            "accuracy": ["accuracy", str(scene), "--ladder", "coarse", "--quiet"],
            "figures": ["figures", "--figure", "fig3", "--from", str(tmp_path / "runs"), "--quiet"]}[command]
    proc = hygromorph(*args, "--out", str(folder))
    line = one_error_line(proc.stderr)
    assert proc.returncode == EXIT_ENVIRONMENT
    assert f"cannot write into {folder}: permission denied; choose another --out" in line
    assert not (tmp_path / "runs").exists()  # figures: no scene was run


# ---------------------------------------------------------------- 4. a full disk


def full_disk(monkeypatch) -> None:
    """Every atomic write gets half its text out, then fails with ENOSPC (as a full disk does)."""
    real_fdopen = os.fdopen

    class FullFile:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, text):
            self.f.write(text[: len(text) // 2])
            self.f.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(outdir.os, "fdopen", lambda fd, *a, **k: FullFile(real_fdopen(fd, *a, **k)))


def _sweep_folder(out: Path) -> None:
    """A finished one-point sweep, as `hygromorph sweep` leaves it, with last week's table."""
    (out / "p1").mkdir(parents=True)
    (out / "sweep.json").write_text(json.dumps({"kind": "sweep", "keys": ["layers.top.fiber_angle"],
                                                "points": [{"folder": "p1", "values": {"layers.top.fiber_angle": 0.0}}]}))
    (out / "p1" / "summary.json").write_text(json.dumps({"hash": "p1", "converged": True, "error": None,
                                                         "tip_displacement": [0.0, 0.0, 1e-3], "units": {}}))


@pytest.mark.parametrize("command,kept", [("run", ("scene.toml", "summary.json")), ("table", ("table.csv", "sweep.json"))])
def test_a_full_disk_names_the_file_and_keeps_what_was_written_before(tmp_path, scene, monkeypatch, capsys,
                                                                      command, kept):
    """`run` fails on its first file (scene.toml), `table` on table.csv: both are left as they were."""
    out = tmp_path / "out"
    if command == "table":
        _sweep_folder(out)
        argv = ["table", str(out)]
    else:
        out.mkdir()
        (out / "summary.json").write_text('{"converged": true}\n')
        argv = ["run", str(scene), "--out", str(out), "--quiet"]
    (out / kept[0]).write_text(f"the previous {kept[0]}\n")
    before = {name: (out / name).read_text() for name in kept}
    full_disk(monkeypatch)
    code = cli.main(argv)
    line = one_error_line(capsys.readouterr().err)
    assert code == EXIT_ENVIRONMENT
    assert f"no space left on device while writing {out / kept[0]}; free space or choose another --out" in line
    assert {name: (out / name).read_text() for name in kept} == before  # intact, not half-written
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))
    assert not (out / "log.txt").exists()  # run: stopped before FreeFEM was launched


# ---------------------------------------------------------------- 5. a run stopped or crashed mid-way




def _run_until_first_step(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    (tmp_path / "slow.toml").write_text(SLOW)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "hygromorph", "run", str(tmp_path / "slow.toml"), "--out", str(out),
                             "--quiet"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    history = out / "raw" / "history.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if history.exists() and len(history.read_text().splitlines()) >= 2 and freefem_processes(str(out / "raw")):
            return proc, out
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"the run was not caught after its first load step: {proc.communicate()[1]}")


def _kept_what_was_computed(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())  # parses: never half-written
    assert summary["converged"] is False
    assert len(pd.read_csv(out / "history.csv")) >= 1  # the accepted steps are kept
    assert not list(out.glob(".*.tmp"))
    assert freefem_processes(str(out / "raw")) == []
    return summary


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_mid_run_keeps_the_history_and_says_interrupted(tmp_path, stop):
    # SIGINT is what Ctrl-C sends to the whole foreground group; here it reaches the driver only,
    # which must stop FreeFEM itself.
    proc, out = _run_until_first_step(tmp_path)
    proc.send_signal(stop)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + stop, stderr
    line = one_error_line(stderr)
    assert f"interrupted by {stop.name}" in line and "log.txt" in line
    assert _kept_what_was_computed(out)["error"] == f"interrupted by {stop.name}"


def test_a_freefem_crash_keeps_the_history_and_is_named(tmp_path):
    proc, out = _run_until_first_step(tmp_path)
    for pid in freefem_processes(str(out / "raw")):  # FreeFem++ only, not the driver
        os.kill(pid, signal.SIGKILL)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_ENVIRONMENT, stderr
    line = one_error_line(stderr)
    assert "FreeFEM crashed (killed by SIGKILL" in line and "log.txt" in line
    assert "FreeFEM crashed (killed by SIGKILL" in _kept_what_was_computed(out)["error"]


# ---------------------------------------------------------------- 6. a factorisation that fails

# What MUMPS_seq prints when a factorisation fails (a run of 17 Dec whose tangent outgrew the
# workspace MUMPS had sized for it); FreeFEM then stops with its assertion exit code, 8.
MUMPS_FAILURE = """ ** ERROR RETURN ** FROM DMUMPS INFO(1)=   -9
 ** INFO(2)=          311919
 On return from DMUMPS, INFOG(1)=              -9
 Erreur Mumps seq: number -9
 Fatal Erreur  MUMPS_seq Factorize
Exec error : MUMPS_seq Factorize
"""


@pytest.mark.parametrize("code, advice", [(-9, "solver.max_step"), (-10, "boundary.support"), (-13, "mesh.quality"),
                                          (-3, "MUMPS users' guide")])
def test_a_failed_factorisation_names_the_mumps_error_and_what_to_change(code, advice):
    log = MUMPS_FAILURE.replace("-9", str(code))
    line = diagnose(log, 8)
    assert line == linear_solver_failure(log)    # not the generic "a FreeFEM assertion failed"
    assert f"the linear solver MUMPS failed (error {code})" in line and advice in line
    assert linear_solver_failure("hm-done converged=1\n") == ""
