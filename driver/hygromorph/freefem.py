"""Launching FreeFEM: find it, set its paths, run one script, stream its log, report its exit.

Write -> run -> read: the caller writes the inputs (mesh, arguments), this module runs FreeFem++
in the output folder with the log going to a file, and the caller reads the named result files.
Console lines starting with "hm-progress" are progress for people and are passed to a callback;
no result is ever parsed from the console.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .errors import HygromorphError

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_EDP_DIR = PACKAGE_DIR.parent.parent / "edp"
DEFAULT_PLUGIN_DIR = Path("/usr/lib/freefem++")

# Exit codes of the hygromorph scripts (see edp/steady.edp)
EXIT_NOT_CONVERGED = 3
EXIT_BAD_MESH = 4


class FreeFemError(HygromorphError, RuntimeError):
    """FreeFEM could not run or failed; the message says what to do."""


@dataclass
class FreeFemRun:
    returncode: int
    wall_s: float
    log_path: Path
    error_line: str  # the script's own "hygromorph error:" line, or FreeFEM's, or ""
    interrupted: str = ""  # name of the signal that stopped the run, if any


def edp_dir() -> Path:
    return Path(os.environ.get("HYGROMORPH_EDP", DEFAULT_EDP_DIR))


def freefem_executable() -> str:
    """Path of FreeFem++ (HYGROMORPH_FREEFEM, else PATH); a one-line FreeFemError when it is missing."""
    configured = os.environ.get("HYGROMORPH_FREEFEM")
    install = "install it with `make setup` (Debian packages freefem++ libfreefem++)"
    if configured:
        if not Path(configured).is_file() or not os.access(configured, os.X_OK):
            raise FreeFemError(f"FreeFem++ not found at HYGROMORPH_FREEFEM={configured} (no such executable file); "
                               f"{install} or set HYGROMORPH_FREEFEM=/path/to/FreeFem++ (or unset it to use PATH)")
        return configured
    exe = shutil.which("FreeFem++")
    if not exe:
        raise FreeFemError(f"FreeFem++ not found on PATH; {install} or set HYGROMORPH_FREEFEM=/path/to/FreeFem++")
    return exe


def freefem_environment() -> dict[str, str]:
    env = dict(os.environ)
    plugins = env.get("FF_LOADPATH") or str(DEFAULT_PLUGIN_DIR)
    env["FF_LOADPATH"] = plugins
    env["FF_INCLUDEPATH"] = str(edp_dir())
    return env


PLUGIN_LOAD = re.compile(r'^\s*load\s+"([^"]+)"', re.MULTILINE)
INCLUDE = re.compile(r'^\s*include\s+"([^"]+)"', re.MULTILINE)
MAIN_SCRIPTS = ("steady.edp", "transient.edp")


def required_plugins(scripts: tuple[str, ...] = MAIN_SCRIPTS) -> list[str]:
    """The plugins that edp/<script>s load (their `load "name"` lines, includes followed), sorted."""
    names: set[str] = set()
    seen: set[Path] = set()
    todo = [edp_dir() / script for script in scripts]
    while todo:
        path = todo.pop()
        if path in seen or not path.exists():
            continue
        seen.add(path)
        text = path.read_text(errors="replace")
        names.update(PLUGIN_LOAD.findall(text))
        todo.extend(edp_dir() / name for name in INCLUDE.findall(text))
    return sorted(names)


def plugin_failure(log_text: str) -> str:
    """The one-line diagnosis of a plugin FreeFEM could not load, from its console output, or ""."""
    match = re.search(r"Load error\s*:\s*(\S+)", log_text)
    if not match:
        return ""
    name = match.group(1)
    prefixes = re.search(r"list prefix:\s*(.*?)\s*list suffix", log_text)
    folders = [f for f in re.findall(r"'([^']*)'", prefixes.group(1)) if f not in ("", "./")] if prefixes else []
    looked = f" (looked in {', '.join(folders)})" if folders else ""
    dlerror = re.search(r"dlerror\s*:\s*(.+)", log_text)
    if dlerror and not dlerror.group(1).startswith(f"{name}.so:"):  # found, but a library it needs is not
        looked += f" ({dlerror.group(1).strip()})"
    return (f"FreeFEM could not load the plugin {name}{looked}; install libfreefem++ (`make setup`) or set "
            f"FF_LOADPATH to the folder holding {name}.so (Debian: {DEFAULT_PLUGIN_DIR})")


# MUMPS's error codes (INFO(1), MUMPS users' guide, section "Error diagnostics") by what they mean
# for a run here, and what to change.
MUMPS_SINGULAR = (-6, -10)
MUMPS_MEMORY = (-13, -19)
MUMPS_WORKSPACE = (-8, -9, -14, -15, -17, -20, -27)
SMALLER_STEPS = "smaller load steps (solver.max_step) or time steps (solver.max_time_step)"


def linear_solver_failure(log_text: str) -> str:
    """The one-line diagnosis of a failed MUMPS factorisation, from FreeFEM's console output, or ""."""
    match = re.search(r"Erreur Mumps seq: number\s*(-?\d+)", log_text) or re.search(r"INFO\(1\)=\s*(-?\d+)", log_text)
    if not match:
        return ""
    code = int(match.group(1))
    what = f"the linear solver MUMPS failed (error {code})"
    if code in MUMPS_SINGULAR:
        return (f"{what}: the tangent is singular; a body with a mechanism (check boundary.support) or a state "
                f"at a limit point, which {SMALLER_STEPS} avoid")
    if code in MUMPS_MEMORY:
        return f"{what}: out of memory factorising the tangent; use a coarser mesh (mesh.quality) or more memory"
    if code in MUMPS_WORKSPACE:
        return (f"{what}: its workspace, sized before the factorisation, was too small for the pivoting of a nearly "
                f"singular tangent; {SMALLER_STEPS} keep the tangent away from such states")
    return f"{what}; see log.txt and the MUMPS users' guide"


_CHECKED: dict[tuple[str, ...], str] = {}


def check_freefem(scripts: tuple[str, ...] = MAIN_SCRIPTS) -> str:
    """Checks, before anything is launched, that FreeFem++ runs and loads every plugin edp/<scripts>
    need (a trivial script loading them, a few hundredths of a second); returns FreeFEM's version,
    e.g. '4.9'. Raises FreeFemError with one line saying what to do. Checked once per process for a
    given executable, FF_LOADPATH, edp folder and set of plugins."""
    exe = freefem_executable()
    env = freefem_environment()
    plugins = required_plugins(scripts)
    key = (exe, env["FF_LOADPATH"], env["FF_INCLUDEPATH"], *plugins)
    if key in _CHECKED:
        return _CHECKED[key]
    with tempfile.TemporaryDirectory(prefix="hygromorph-check-") as tmp:
        script = Path(tmp) / "check.edp"
        script.write_text("".join(f'load "{name}"\n' for name in plugins) + 'cout << "hygromorph-check-ok" << endl;\n')
        try:
            proc = subprocess.run([exe, "-nw", "-ne", str(script)], cwd=tmp, env=env, capture_output=True, text=True,
                                  errors="replace", timeout=60)
        except OSError as err:
            raise FreeFemError(f"cannot run {exe}: {err.strerror}; reinstall it with `make setup` or set "
                               "HYGROMORPH_FREEFEM=/path/to/FreeFem++") from None
        except subprocess.TimeoutExpired:
            raise FreeFemError(f"{exe} did not finish a trivial script in 60 s; check the FreeFEM installation "
                               "(`make setup`)") from None
    text = proc.stdout + proc.stderr
    if proc.returncode != 0 or "hygromorph-check-ok" not in text:
        reason = plugin_failure(text)
        if not reason:
            last = next((line.strip() for line in reversed(text.splitlines()) if line.strip()), "no output")
            reason = (f"{exe} fails on a trivial script (exit code {proc.returncode}: {last}); reinstall FreeFEM "
                      "with `make setup` or set HYGROMORPH_FREEFEM=/path/to/FreeFem++")
        raise FreeFemError(reason)
    match = re.search(r"FreeFem\+\+ v(\S+)", text)
    _CHECKED[key] = match.group(1) if match else "unknown"
    return _CHECKED[key]


def freefem_version() -> str:
    """FreeFEM's version string, e.g. '4.9' (as the Debian build reports itself), or 'unknown'."""
    try:
        return check_freefem()
    except FreeFemError:
        return "unknown"


SCRIPT_SUFFIXES = (".edp", ".idp")


def file_opening_failure(log_text: str) -> str:
    """The one-line diagnosis of a file FreeFEM could not open, or "": a missing script or include
    points at the installation (edp/), any other file at the run's output folder."""
    lines = log_text.splitlines()
    for number, line in enumerate(lines):
        if "lex: Error input opening file" in line:
            names = [m.group(1) for later in lines[number:number + 3]
                     if (m := re.search(r"line number :\d+, (\S+)", later))]
            include = f" {names[0]}" if names else ""
            return (f"FreeFEM could not open the script or include{include}; is {edp_dir()} complete? (reinstall "
                    "the project's edp/ folder or set HYGROMORPH_EDP to it)")
        match = re.match(r"\s*Error opening file (\S.*)$", line)
        if match:
            path = match.group(1).strip()
            if path.endswith(SCRIPT_SUFFIXES):
                return f"FreeFEM could not open the script or include {path}; is {edp_dir()} complete?"
            return (f"FreeFEM could not open {path}, a file of the run's output folder; check that "
                    f"{Path(path).parent} exists and can be written, or choose another --out")
    return ""


def diagnose(log_text: str, returncode: int) -> str:
    """The one-line reason a FreeFEM run failed, from its console output and exit code."""
    for line in log_text.splitlines():
        if line.startswith("hygromorph error:"):
            return line.removeprefix("hygromorph error:").strip()
    plugin = plugin_failure(log_text)
    if plugin:
        return plugin
    opening = file_opening_failure(log_text)
    if opening:
        return opening
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"FreeFEM crashed (killed by {name}{'; out of memory?' if name == 'SIGKILL' else ''})"
    solver = linear_solver_failure(log_text)
    if solver:
        return solver
    if returncode == 8:
        return "a FreeFEM assertion failed (see log.txt)"
    for line in reversed(log_text.splitlines()):
        if "Error" in line or "error" in line:
            return f"FreeFEM failed: {line.strip()}"
    return f"FreeFEM exited with code {returncode}" if returncode else ""


def run_script(script: str, args: list[str], workdir: Path, log_path: Path,
               progress: Callable[[str], None] | None = None) -> FreeFemRun:
    """Runs edp/<script> with `args` in `workdir`; the full console output goes to `log_path`.

    SIGINT and SIGTERM received meanwhile stop FreeFEM and are reported in `interrupted`; the
    caller then records the run as not converged (nothing already written is touched).
    """
    exe = freefem_executable()
    script_path = edp_dir() / script
    if not script_path.exists():
        raise FreeFemError(f"FreeFEM script {script_path} is missing")
    cmd = [exe, "-nw", "-ne", str(script_path), *args]
    interrupted = {"name": ""}
    start = time.monotonic()
    with open(log_path, "w", buffering=1) as log:
        log.write("# " + " ".join(cmd) + "\n")
        proc = subprocess.Popen(cmd, cwd=workdir, env=freefem_environment(), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, bufsize=1, start_new_session=True)

        def stop(signum, _frame):
            interrupted["name"] = signal.Signals(signum).name
            try:
                os.killpg(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass

        previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                log.write(line)
                if progress and line.startswith("hm-"):
                    progress(line.rstrip("\n"))
            returncode = proc.wait()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    wall = time.monotonic() - start
    text = log_path.read_text(errors="replace")
    error = "" if returncode == 0 else diagnose(text, returncode)
    if interrupted["name"]:
        error = f"interrupted by {interrupted['name']}"
    return FreeFemRun(returncode, wall, log_path, error, interrupted["name"])
