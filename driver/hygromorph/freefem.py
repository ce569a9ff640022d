"""Launching FreeFEM: find it, set its paths, run one script, stream its log, report its exit.

Write -> run -> read: the caller writes the inputs (mesh, arguments), this module runs FreeFem++
in the output folder with the log going to a file, and the caller reads the named result files.
Console lines starting with "hm-progress" are progress for people and are passed to a callback;
no result is ever parsed from the console.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_EDP_DIR = PACKAGE_DIR.parent.parent / "edp"
DEFAULT_PLUGIN_DIR = Path("/usr/lib/freefem++")

# Exit codes of the hygromorph scripts (see edp/steady.edp)
EXIT_NOT_CONVERGED = 3
EXIT_BAD_MESH = 4


class FreeFemError(RuntimeError):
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
    """Path of FreeFem++ (HYGROMORPH_FREEFEM or PATH); a clear error when it is missing."""
    exe = os.environ.get("HYGROMORPH_FREEFEM") or shutil.which("FreeFem++")
    if not exe or not Path(exe).exists():
        raise FreeFemError("FreeFem++ not found: run `make setup` (installs Debian's freefem++ and libfreefem++), "
                           "or set HYGROMORPH_FREEFEM to its path")
    return exe


def freefem_environment() -> dict[str, str]:
    env = dict(os.environ)
    plugins = env.get("FF_LOADPATH") or str(DEFAULT_PLUGIN_DIR)
    env["FF_LOADPATH"] = plugins
    env["FF_INCLUDEPATH"] = str(edp_dir())
    return env


def freefem_version() -> str:
    """FreeFEM's version string, e.g. '4.9' (as the Debian build reports itself)."""
    try:
        out = subprocess.run([freefem_executable()], capture_output=True, text=True, timeout=30,
                             env=freefem_environment()).stdout
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    for word in out.split():
        if word[:1].isdigit() and "." in word:
            return word
    return "unknown"


def _diagnose(log_text: str, returncode: int) -> str:
    for line in log_text.splitlines():
        if line.startswith("hygromorph error:"):
            return line.removeprefix("hygromorph error:").strip()
    for line in log_text.splitlines():
        if "Load error" in line or "dlerror" in line:
            return (f"a FreeFEM plugin failed to load ({line.strip()}); check that libfreefem++ is installed "
                    f"(`make setup`) and that FF_LOADPATH points to its plugins ({DEFAULT_PLUGIN_DIR})")
    for line in log_text.splitlines():
        if "Error opening file" in line or "lex: Error input opening file" in line:
            return f"FreeFEM could not open a script or include ({line.strip()}); is {edp_dir()} complete?"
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
    error = "" if returncode == 0 else _diagnose(text, returncode)
    if interrupted["name"]:
        error = f"interrupted by {interrupted['name']}"
    return FreeFemRun(returncode, wall, log_path, error, interrupted["name"])
