"""A point's lifecycle: its folder, its state, its process, a forced rerun's staging and swap.

  <hash>/       one folder per point, named by scene_hash(resolved scene, hygromorph version),
                holding a run folder (run.py) and point.json (peak memory of the FreeFEM child, the
                host and, on a Dask cluster, the worker that ran it)

A point whose summary.json carries its hash and is finished (converged, or failed with a
recorded error) is not recomputed unless `force`; one interrupted or never finished is run
again. A forced rerun of a finished point runs in the staging folder .<hash>.rerun/, which
replaces <hash>/ only once it has finished: until then the previous results stay readable, and
an interrupted rerun leaves them as they were. An output folder is held by one sweep at a time
(FolderLock).
"""
from __future__ import annotations

import fcntl
import json
import os
import resource
import shutil
import signal
import socket
import sys
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import HygromorphError
from .spec import Point


def point_state(folder: Path, expected_hash: str) -> str:
    """'converged', 'failed' (an error recorded by a finished run), or 'pending' (to be run)."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return "pending"
    if summary.get("hash") != expected_hash:
        return "pending"
    error = summary.get("error") or ""
    if error == "running" or error.startswith("interrupted"):  # run_scene's placeholder, or a stopped run
        return "pending"
    return "converged" if summary.get("converged") else "failed"


def _failed_summary(point: Point, error: str) -> dict[str, Any]:
    return {"scene": point.scene["name"], "hash": point.hash, "converged": False, "error": error,
            "hygromorph_version": __version__}


class _Stopped(BaseException):
    """A point process got SIGTERM or SIGINT outside FreeFEM (while meshing or writing results)."""


def _stop_point(signum: int, _frame: Any) -> None:
    raise _Stopped(signal.Signals(signum).name)


def staging_folder(folder: Path) -> Path:
    """Where a forced rerun of a finished point runs until it replaces the point's folder."""
    return folder.parent / f".{folder.name}.rerun"


def _retired_folder(folder: Path) -> Path:
    return folder.parent / f".{folder.name}.old"


def recover_point(folder: Path) -> None:
    """Tidies what a forced rerun can leave behind when it is killed: an unfinished staging folder
    (dropped; the point's own folder was never touched) or, killed between the two renames of the
    swap, the previous results set aside (put back)."""
    retired = _retired_folder(folder)
    if retired.exists():
        if folder.exists():
            shutil.rmtree(retired, ignore_errors=True)
        else:
            try:
                os.replace(retired, folder)
            except FileNotFoundError:  # a stale view of a shared file system: nothing to put back
                pass
    staging = staging_folder(folder)
    if staging.exists():
        shutil.rmtree(staging, ignore_errors=True)


def _swap_in(staging: Path, folder: Path) -> None:
    """Replaces `folder` by `staging`; SIGINT and SIGTERM wait until it is done (recover_point
    repairs a SIGKILL between the two renames)."""
    retired = _retired_folder(folder)
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        shutil.rmtree(retired, ignore_errors=True)
        if folder.exists():
            os.replace(folder, retired)
        os.replace(staging, folder)
        shutil.rmtree(retired, ignore_errors=True)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def _point_process(scene: dict[str, Any], folder: str, point_hash: str, render: bool, replace: bool = False,
                   worker: str = "") -> None:
    """Body of a point's process, wherever it runs (a local process or one a Dask worker starts):
    one run, then point.json with the FreeFEM child's peak memory and where it ran.

    A signal during FreeFEM is handled by freefem.run_script (the run records "interrupted");
    one outside it is recorded here, unless the run had already finished its summary. With
    `replace` (a forced rerun of a finished point) the run goes to a staging folder that replaces
    the point's folder only once it has finished: until then, and for good if it is interrupted,
    the previous results stay as they were.
    """
    signal.signal(signal.SIGTERM, _stop_point)
    signal.signal(signal.SIGINT, _stop_point)
    from ..run import run_scene, write_atomic

    from ..outdir import OutputError

    final = Path(folder)
    out = staging_folder(final) if replace else final
    if replace:
        shutil.rmtree(out, ignore_errors=True)
    try:
        try:
            run_scene(scene, out, render=render)
        except _Stopped as stopped:
            if replace:
                shutil.rmtree(out, ignore_errors=True)
            elif point_state(out, point_hash) not in ("converged", "failed"):
                out.mkdir(parents=True, exist_ok=True)
                point = Point({}, scene, point_hash)
                write_atomic(out / "summary.json",
                             json.dumps(_failed_summary(point, f"interrupted by {stopped}"), indent=2) + "\n")
            return
        except OutputError:  # a full disk: run_scene recorded it if a small file still fitted
            return
        except Exception as err:  # recorded as the point's failure; the other points go on
            out.mkdir(parents=True, exist_ok=True)
            point = Point({}, scene, point_hash)
            write_atomic(out / "summary.json",
                         json.dumps(_failed_summary(point, f"{type(err).__name__}: {err}"), indent=2) + "\n")
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024  # kB on Linux
        write_atomic(out / "point.json", json.dumps({"hash": point_hash, "peak_rss_bytes": peak,
                                                     "host": socket.gethostname(), "worker": worker}, indent=2) + "\n")
    except OutputError:  # the parent finds the point without a summary and reports the full disk
        return
    if replace:
        if point_state(out, point_hash) == "pending":  # stopped inside FreeFEM: keep the previous results
            shutil.rmtree(out, ignore_errors=True)
        else:
            try:
                _swap_in(out, final)
            except _Stopped:  # held off during the swap, delivered after it: the new results are in place
                pass


def point_main() -> None:
    """Entry of a point's process started by a Dask worker: the arguments of _point_process as JSON on stdin."""
    _point_process(**json.loads(sys.stdin.read()))


class SweepError(HygromorphError, RuntimeError):
    """The sweep cannot run (its folder is busy); the message says what to do."""


class ClusterError(SweepError):
    """--dask names no Dask scheduler that answers; nothing was launched."""


class FolderLock:
    """An exclusive lock on an output folder: two sweeps never run the same points at once."""

    def __init__(self, out: Path) -> None:
        self.path = out / ".lock"
        self.fd: int | None = None

    def __enter__(self) -> "FolderLock":
        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            self.fd = None
            raise SweepError(f"another sweep is running in {self.path.parent}; wait for it or choose another --out") from None
        return self

    def __exit__(self, *_exc: object) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None
