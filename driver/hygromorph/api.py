"""The Python API (notebooks, scripts): Scene, run, Result, load_result, sweep (docs/api.md).

The same code paths as the CLI: `hygromorph run` and `run` both call `execute_run`, `hygromorph
sweep` and `sweep` both call `prepare_sweep` and then sweep.run_sweep (cached, resumable point
folders). Where the CLI prints an error and exits with a code, the API raises:

    exit 2 (bad input)                 SceneError
    exit 1 (environment, FreeFEM)      FreeFemError, OutputError, SweepError
    exit 3 (not converged)             NotConverged, carrying .result
    exit 130 / 143 (SIGINT / SIGTERM)  Interrupted, carrying .result
"""
from __future__ import annotations

import copy
import json
import os
import signal
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Literal, Mapping, Union

from . import __version__
from .errors import Interrupted, NotConverged, ResultError
from .freefem import FreeFemError
from .outdir import user_path
from .scene import _toml_scalar, load_scene_file, resolve, scene_hash, set_dotted, to_toml

if TYPE_CHECKING:
    import meshio
    import pandas as pd

    from .sweep import Sweep

PathLike = Union[str, os.PathLike]
Status = Literal["converged", "not converged", "interrupted", "failed"]


@dataclass(frozen=True)
class Scene:
    """A scene as given (a raw dict, the TOML file's tables) and the file it came from; immutable:
    `set` returns a new Scene. Checked only when resolved (`resolved`, `run`)."""

    data: dict[str, Any]
    source: Path | None = None

    @classmethod
    def load(cls, path: PathLike) -> Scene:
        """Reads a scene TOML file (SceneError when it is missing or not TOML); name: the file's stem unless set."""
        path = user_path(path)
        return cls(load_scene_file(path), path)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scene:
        """A scene from a nested dict of tables, as a TOML file would give it (copied)."""
        return cls(copy.deepcopy(dict(data)))

    def set(self, dotted_key: str, value: Any) -> Scene:
        """A new Scene with `dotted_key` (e.g. "layers.top.fiber_angle") set to the Python value `value`."""
        data = copy.deepcopy(self.data)
        set_dotted(data, dotted_key, value)
        return Scene(data, self.source)

    @property
    def name(self) -> str:
        return str(self.data.get("name", "scene"))

    @property
    def resolved(self) -> dict[str, Any]:
        """Every value filled in and checked (a new dict each time); SceneError with the CLI's message."""
        return resolve(copy.deepcopy(self.data))

    @property
    def hash(self) -> str:
        """The identity of the resolved scene and solver version: the folder name of a sweep's point."""
        return scene_hash(self.resolved, __version__)

    def to_toml(self, resolved: bool = False) -> str:
        """The scene as TOML text (as given, or with every value when `resolved`); Scene.load reads it back."""
        return to_toml(self.resolved if resolved else self.data)


SceneLike = Union[Scene, PathLike, Mapping[str, Any]]


@dataclass(frozen=True)
class Result:
    """A run folder read back: the summary at once, the tables, mesh and scene when first asked for."""

    folder: Path
    summary: dict[str, Any] = field(repr=False)

    @property
    def converged(self) -> bool:
        return bool(self.summary.get("converged"))

    def _file(self, name: str) -> Path:
        path = self.folder / name
        if not path.exists():
            why = self.summary.get("error") or "see log.txt"
            raise ResultError(f"{path} not written (converged: {self.converged}; {why})")
        return path

    def _table(self, name: str) -> pd.DataFrame:
        import pandas as pd
        return pd.read_csv(self._file(name))

    @cached_property
    def midline(self) -> pd.DataFrame:
        """midline.csv: the mid-line along X with its frame, curvatures k1, k2 and twist tau (1/m)."""
        return self._table("midline.csv")

    @cached_property
    def history(self) -> pd.DataFrame:
        """history.csv: one row per accepted load (or time) step."""
        return self._table("history.csv")

    @cached_property
    def newton(self) -> pd.DataFrame:
        """newton.csv: one row per Newton iteration."""
        return self._table("newton.csv")

    @cached_property
    def mesh(self) -> meshio.Mesh:
        """shape.vtu (meshio): the mesh with the displacement and the layer fields."""
        import meshio
        return meshio.read(self._file("shape.vtu"))

    @property
    def picture(self) -> Path | None:
        """shape.png, or None when it was not written (render=False, a failed run)."""
        path = self.folder / "shape.png"
        return path if path.exists() else None

    @cached_property
    def scene(self) -> dict[str, Any]:
        """scene.toml: the fully resolved scene that was run."""
        with open(self._file("scene.toml"), "rb") as f:
            return tomllib.load(f)


def load_result(folder: PathLike) -> Result:
    """A finished or partial run folder; ResultError (the message `hygromorph show` prints) without summary.json."""
    path = user_path(folder) / "summary.json"
    if not path.exists():
        raise ResultError(f"{path} not found; give a folder written by `hygromorph run`")
    try:
        summary = json.loads(path.read_text())
    except ValueError as err:
        raise ResultError(f"{path} is not valid JSON: {err}") from None
    return Result(path.parent, summary)


# ---------------------------------------------------------------- shared with the CLI


class _Stopped(BaseException):
    """SIGINT or SIGTERM outside FreeFEM (meshing, writing results); inside it run_script handles them."""


def _raise_stopped(signum: int, _frame: Any) -> None:
    raise _Stopped(signal.Signals(signum).name)


def execute_run(scene: dict[str, Any], out: Path, progress: Callable[[str], None] | None = None,
                render: bool = True) -> tuple[dict[str, Any], str]:
    """`hygromorph run` between resolving and printing: runs a resolved scene into the absolute
    folder `out`; SIGINT/SIGTERM outside FreeFEM are recorded as "interrupted by SIG..."
    (run.mark_interrupted). Returns the summary ({} if none was written) and the signal's name ("")."""
    from .run import mark_interrupted, run_scene

    previous = {s: signal.signal(s, _raise_stopped) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return run_scene(scene, out, progress=progress, render=render), ""
    except _Stopped as stopped:
        mark_interrupted(out, str(stopped))
        summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
        return summary, str(stopped)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def run_status(summary: dict[str, Any], stopped: str, out: Path) -> tuple[Status, str]:
    """How a run ended (the CLI's exit code: 0, 3, 130/143, 1) and the message `hygromorph run` prints."""
    if summary.get("converged"):
        return "converged", ""
    error = summary.get("error") or (f"interrupted by {stopped}" if stopped else "the solver did not converge")
    message = error + (f" (details in {out}/log.txt)" if (out / "log.txt").exists() else "")
    if error.startswith("interrupted by SIG"):
        return "interrupted", message
    return ("not converged" if summary.get("load_fraction") is not None else "failed"), message


def prepare_sweep(path: Path, jobs: int | None, dask: str | None) -> Sweep:
    """`hygromorph sweep`'s checks of its arguments (SceneError) and the sweep file, read."""
    from .cli import _check_jobs
    from .sweep import load_sweep

    _check_jobs(jobs)
    if dask and jobs is not None:
        from .schema import SceneError
        raise SceneError("--jobs", "cannot be combined with --dask",
                         "on a cluster each worker thread runs one point: set the threads with `dask worker --nthreads`")
    return load_sweep(path)


# ---------------------------------------------------------------- runs and sweeps


def run(scene: SceneLike, out: PathLike | None = None, *, quality: str | None = None,
        progress: Callable[[str], None] | bool | None = None, render: bool = True) -> Result:
    """Solves a scene into `out` (default results/<scene name>) exactly as `hygromorph run`.

    `quality` overrides mesh.quality; `progress` is True (the CLI's status line on stderr) or a
    function called with each progress line of the solver. Raises SceneError (nothing launched),
    FreeFemError / OutputError, NotConverged or Interrupted (both carrying `.result`).
    """
    given = scene if isinstance(scene, Scene) else Scene.from_dict(scene) if isinstance(scene, Mapping) else Scene.load(scene)
    resolved = (given.set("mesh.quality", quality) if quality else given).resolved
    folder = user_path(out if out is not None else Path("results") / resolved["name"])
    status_line: Any = None
    if progress is True:
        from .cli import Progress
        status_line = Progress(True)
    callback = status_line or (progress if callable(progress) else None)
    try:
        summary, stopped = execute_run(resolved, folder, progress=callback, render=render)
    finally:
        if status_line:
            status_line.close()
    status, message = run_status(summary, stopped, folder)
    result = Result(folder, summary) if summary else None
    if status == "converged" and result:
        return result
    if status == "interrupted":
        raise Interrupted(message, str(summary.get("error") or "").removeprefix("interrupted by ") or stopped, result)
    if status == "not converged" and result:
        raise NotConverged(message, result)
    failure = FreeFemError(message)
    failure.result = result
    raise failure


def sweep(sweep: PathLike, out: PathLike, *, jobs: int | None = None, quality: str | None = None,
          overrides: Iterable[str] | Mapping[str, Any] = (), force: bool = False, render: bool = True,
          progress: bool = False, dask: str | None = None) -> pd.DataFrame:
    """Runs a sweep file into `out` exactly as `hygromorph sweep` and returns its table (table.csv).

    Finished points are reused (their folders are named by the resolved scene's hash) unless
    `force`; failed points are rows with converged False and their error. `overrides` are
    "KEY=VALUE" texts (as --set) or a mapping of keys to Python values. Raises SceneError,
    SweepError / ClusterError, FreeFemError / OutputError, or Interrupted (carrying `.table`).
    """
    from .sweep import run_sweep

    assignments = ([f"{k}={_toml_scalar(v)}" for k, v in overrides.items()] if isinstance(overrides, Mapping)
                   else list(overrides))
    folder = user_path(out)
    plan = prepare_sweep(user_path(sweep), jobs, dask)
    outcome, table = run_sweep(plan, folder, jobs=jobs, force=force, quality=quality, overrides=assignments,
                               render=render, progress=progress, dask=dask)
    if outcome.stopped_by:
        raise Interrupted(f"sweep stopped by {outcome.stopped_by}; {outcome.converged} converged, {outcome.failed} "
                          f"failed, {outcome.pending} not run (call sweep again to resume)", outcome.stopped_by,
                          table=table)
    return table
