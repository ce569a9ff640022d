"""Parameter sweeps: many points of one base scene, run in parallel, resumable, into one table.

A sweep file (TOML, `cases/sweeps/`):

    base = "../fig5a.toml"          # scene file, relative to the sweep file
    quality = "draft"               # optional: mesh.quality of every point
    [vary]                          # cartesian product of these values
    "layers.top.fiber_angle" = {start = 0.0, stop = 90.0, step = 15.0}
    "geometry.width" = [0.001, 0.002]
    [zip]                           # lists of equal length, varied together (one point per row)
    "geometry.thickness_top" = [1e-4, 2e-4]
    "geometry.thickness_bottom" = [2e-4, 1e-4]

A range {start, stop, step} holds start, start + step, ... up to stop, and stop itself when it
lands on the grid (within 1e-9 of a step). Every point's scene is resolved and checked before
anything is launched.

Output folder DIR:
  sweep.json    the sweep: source, varied keys, one entry per point (folder, values)
  <hash>/       one folder per point, named by scene_hash(resolved scene, hygromorph version),
                holding a run folder (run.py) and point.json (peak memory of the FreeFEM child, the
                host and, on a Dask cluster, the worker that ran it)
  table.csv     one row per finished point (converged or failed), SI units in column names
  table.png     curvature, twist and pitch against the first varied key

A point whose summary.json carries its hash and is finished (converged, or failed with a
recorded error) is not recomputed unless `force`; one interrupted or never finished is run
again. A forced rerun of a finished point runs in the staging folder .<hash>.rerun/, which
replaces <hash>/ only once it has finished: until then the previous results stay readable, and
an interrupted rerun leaves them as they were. Points run in separate processes, one FreeFEM
each, on this machine (`jobs` at once) or on a Dask cluster (`dask`, a scheduler address: each
task starts the same point process on its worker, which writes into the shared output folder);
SIGINT or SIGTERM stops them all (their summaries say "interrupted"; points still queued on the
cluster are cancelled) and the table is written for what is finished.
"""
from __future__ import annotations

import copy
import fcntl
import itertools
import json
import math
import multiprocessing
import os
import resource
import shutil
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_for
from pathlib import Path
from typing import Any, Iterable

import pandas as pd

from . import __version__
from .errors import HygromorphError
from .scene import apply_overrides, load_scene_file, read_toml, resolve, scene_hash, set_dotted
from .schema import SceneError

SWEEP_KEYS = {"base", "quality", "vary", "zip", "name", "description"}
GRID_SLACK = 1e-9  # a range's stop is included when within this fraction of a step of the grid
STOP_GRACE_S = 30.0  # how long stopped points get to write their summaries before being killed

# Table columns of the summary's vectors, and the unit suffixes of its scalars (SI)
VECTOR_COLUMNS = {"tip_displacement": ("tip_ux", "tip_uy", "tip_uz"), "curvature": ("curvature_k1", "curvature_k2")}
UNIT_SUFFIX = {"m": "m", "1/m": "per_m", "J": "J", "s": "s", "Pa": "Pa", "J/mol": "J_per_mol"}
NOT_OUTPUTS = {"scene", "hash", "units", "converged", "error", "warnings", "freefem_version", "hygromorph_version"}
# Always present, in this order, after the varied keys (further outputs follow them)
CORE_COLUMNS = ("tip_ux_m", "tip_uy_m", "tip_uz_m", "curvature_k1_per_m", "curvature_k2_per_m", "twist_per_m",
                "width_curvature_per_m", "helix_radius_m", "helix_pitch_m", "turns", "self_overlap")
TAIL_COLUMNS = ("dofs", "newton_iterations", "load_steps", "wall_s", "peak_rss_bytes", "host", "converged", "error",
                "warnings", "folder")


@dataclass(frozen=True)
class Point:
    """One point: the values it sets (dotted key -> value) and its resolved scene."""

    values: dict[str, Any]
    scene: dict[str, Any]
    hash: str

    @property
    def folder(self) -> str:
        return self.hash


@dataclass
class Sweep:
    """A parsed sweep file: the base scene (raw), its varied keys and the points' values."""

    name: str
    source: Path
    base: Path
    quality: str | None
    keys: list[str]
    combos: list[dict[str, Any]]


# ---------------------------------------------------------------- sweep files


def expand_range(key: str, spec: dict[str, Any]) -> list[float | int]:
    """Values of a range {start, stop, step}: start + i step up to stop (stop included when on the grid)."""
    unknown = set(spec) - {"start", "stop", "step"}
    missing = {"start", "stop", "step"} - set(spec)
    if unknown or missing:
        raise SceneError(key, "a range is a table {start, stop, step}",
                         f"unknown: {', '.join(sorted(unknown))}" if unknown else f"missing: {', '.join(sorted(missing))}")
    start, stop, step = spec["start"], spec["stop"], spec["step"]
    for name, value in (("start", start), ("stop", stop), ("step", step)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SceneError(f"{key}.{name}", f"expected a finite number, got {value!r}")
    if step == 0 or (stop - start) * step < 0:
        raise SceneError(f"{key}.step", f"step {step!r} does not lead from {start!r} to {stop!r}",
                         "use a non-zero step with the sign of stop - start")
    count = int(math.floor((stop - start) / step + GRID_SLACK)) + 1
    integers = all(isinstance(v, int) for v in (start, stop, step))
    values: list[float | int] = []
    for i in range(count):
        value = start + i * step
        values.append(int(value) if integers else float(f"{value:.12g}"))
    return values


def _values(key: str, spec: Any) -> list[Any]:
    if isinstance(spec, dict):
        return expand_range(key, spec)
    if isinstance(spec, list):
        if not spec:
            raise SceneError(key, "an empty list of values")
        if any(isinstance(v, (list, dict)) for v in spec):
            raise SceneError(key, "values must be scalars (numbers, strings)")
        return list(spec)
    raise SceneError(key, f"expected a list of values or a range {{start, stop, step}}, got {spec!r}")


def flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys of a [vary] or [zip] table: `layers.top.fiber_angle = [...]` without quotes is a
    nested table in TOML; a table with a `start` is a range, not a level of keys."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict) and "start" not in value:
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def expand(vary: dict[str, Any], zipped: dict[str, Any] | None = None) -> tuple[list[str], list[dict[str, Any]]]:
    """The varied keys and the points' values: the cartesian product of `vary` times the rows of `zip`."""
    vary, zipped = flatten(vary), flatten(zipped or {})
    both = sorted(set(vary) & set(zipped))
    if both:
        raise SceneError(both[0], "is in both [vary] and [zip]", "list each key once")
    axes = [(key, _values(f"vary.{key}", spec)) for key, spec in vary.items()]
    rows: list[dict[str, Any]] = [{}]
    if zipped:
        columns = {key: _values(f"zip.{key}", spec) for key, spec in zipped.items()}
        lengths = {key: len(v) for key, v in columns.items()}
        if len(set(lengths.values())) > 1:
            raise SceneError("zip", "lists of different lengths: " + ", ".join(f"{k} has {n}" for k, n in lengths.items()),
                             "the lists of [zip] are varied together and need the same length")
        n = next(iter(lengths.values()))
        rows = [{key: columns[key][i] for key in columns} for i in range(n)]
    keys = [key for key, _ in axes] + list(zipped)
    if not keys:
        raise SceneError("vary", "nothing is varied", "add a [vary] or [zip] table")
    combos = []
    for product in itertools.product(*(values for _, values in axes)):
        for row in rows:
            combo = {key: value for (key, _), value in zip(axes, product)}
            combo.update(row)
            combos.append(combo)
    return keys, combos


def load_sweep(path: Path) -> Sweep:
    """Reads and checks a sweep file (the points' scenes are checked by `plan`)."""
    data = read_toml(path, "sweep file")
    for key in data:
        if key not in SWEEP_KEYS:
            raise SceneError(key, "unknown key of a sweep file", "allowed: " + ", ".join(sorted(SWEEP_KEYS)))
    if not isinstance(data.get("base"), str):
        raise SceneError("base", "missing or not a string", 'e.g. base = "../fig5a.toml" (relative to the sweep file)')
    quality = data.get("quality")
    if quality is not None and not isinstance(quality, str):
        raise SceneError("quality", f"expected a string, got {quality!r}")
    for table in ("vary", "zip"):
        if not isinstance(data.get(table, {}), dict):
            raise SceneError(table, "expected a table of dotted scene keys")
    keys, combos = expand(data.get("vary", {}), data.get("zip", {}))
    return Sweep(str(data.get("name", path.stem)), path, (path.parent / data["base"]).resolve(), quality, keys, combos)


def plan(base: dict[str, Any], combos: list[dict[str, Any]], overrides: Iterable[str] = (),
         name: str = "point") -> list[Point]:
    """Resolves and checks every point's scene (SceneError names the key and the point)."""
    raw_base = apply_overrides(base, list(overrides))
    points = []
    for combo in combos:
        raw = copy.deepcopy(raw_base)
        label = ", ".join(f"{k}={v}" for k, v in combo.items())
        raw["name"] = f"{name} {label}"
        for key, value in combo.items():
            set_dotted(raw, key, value)
        try:
            scene = resolve(raw)
        except SceneError as err:
            raise SceneError(err.key, f"{err.message} (at the point {label})", err.hint) from None
        points.append(Point(dict(combo), scene, scene_hash(scene, __version__)))
    return points


def plan_sweep(sweep: Sweep, overrides: Iterable[str] = (), quality: str | None = None) -> list[Point]:
    assignments = []
    if quality or sweep.quality:
        assignments.append(f'mesh.quality="{quality or sweep.quality}"')
    return plan(load_scene_file(sweep.base), sweep.combos, [*assignments, *overrides], sweep.name)


# ---------------------------------------------------------------- running points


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
    from .run import run_scene, write_atomic

    from .outdir import OutputError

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


@dataclass
class Outcome:
    """What `run_points` did: counts of points by state, and the signal that stopped it, if any."""

    converged: int = 0
    failed: int = 0
    pending: int = 0
    ran: int = 0
    stopped_by: str = ""
    states: dict[str, str] = field(default_factory=dict)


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


class ProgressLine:
    """done / failed / remaining and the estimated time left, on stderr."""

    def __init__(self, total: int, enabled: bool = True, label: str = "sweep") -> None:
        self.total, self.enabled, self.label = total, enabled, label
        self.start = time.monotonic()
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, failed: int, running: int, finished_here: int) -> None:
        if not self.enabled:
            return
        remaining = self.total - done - failed
        elapsed = time.monotonic() - self.start
        text = f"{self.label}: {done} done, {failed} failed, {remaining} remaining ({running} running) [{elapsed:.0f} s]"
        if finished_here and remaining:
            text += f" ~{elapsed / finished_here * remaining:.0f} s left"
        if self.tty:
            sys.stderr.write("\r\033[K" + text)
            sys.stderr.flush()
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


# ---------------------------------------------------------------- where points run
#
# A runner starts points (each in a process of its own that calls _point_process) and reports
# those that ended; run_points does the rest (what to run, states, summaries of dead points,
# signals, progress) the same way for both.


Ended = tuple[Point, str, str]  # a point whose process ended, how it ended ("": cleanly), its state ("": unknown)


class LocalRunner:
    """Points in forked processes on this machine, `jobs` at once."""

    def __init__(self, jobs: int | None = None) -> None:
        self.jobs = max(1, jobs or os.cpu_count() or 1)
        self.context = multiprocessing.get_context("fork")
        self.running: dict[Any, tuple[Point, Any]] = {}

    def has_room(self) -> bool:
        return len(self.running) < self.jobs

    def busy(self) -> int:
        """Points started and not yet ended."""
        return len(self.running)

    def running_count(self) -> int:
        return len(self.running)

    def start(self, point: Point, folder: Path, render: bool, replace: bool) -> None:
        process = self.context.Process(target=_point_process, name=f"hygromorph-point-{point.hash}",
                                       args=(point.scene, str(folder), point.hash, render, replace))
        process.start()
        self.running[process.sentinel] = (point, process)

    def wait(self, timeout: float) -> list[Ended]:
        """The points whose process ended within `timeout` s, each with how it ended ("" when it exited
        cleanly) and its state as the process left it ("": to be read from its folder)."""
        ended = []
        for sentinel in wait_for(list(self.running), timeout=timeout):
            point, process = self.running.pop(sentinel)
            process.join()
            ended.append((point, f"the point's process died (exit code {process.exitcode}); see log.txt"
                           if process.exitcode else "", ""))
        return ended

    def stop(self) -> None:
        """SIGTERM to every running point (each records "interrupted")."""
        for _, process in self.running.values():
            if process.exitcode is None:
                process.terminate()

    def kill(self) -> list[Ended]:
        """Stopped points that did not exit in time."""
        ended = []
        for point, process in self.running.values():
            process.kill()
            process.join()
            ended.append((point, f"the point's process was killed (exit code {process.exitcode})", ""))
        self.running.clear()
        return ended

    def close(self) -> None:
        for _, process in self.running.values():  # only after an unexpected error in run_points
            process.kill()
            process.join()
        self.running.clear()


def _dask_point(scene: dict[str, Any], folder: str, point_hash: str, render: bool, replace: bool,
                stop_event: str) -> tuple[int | None, str]:
    """A Dask task: runs one point in a new process on the worker's machine (point_main, i.e. the
    _point_process of local sweeps: its own signals, peak memory and FreeFEM), SIGTERM to it when
    the driver sets `stop_event`. Returns its exit code (None if the sweep was stopped before it
    began) and the point's state as this worker sees its folder (the driver's view of a shared file
    system may lag behind for a moment)."""
    import subprocess

    from distributed import Event, get_worker

    stop = Event(stop_event)
    if stop.is_set():
        return None, "pending"
    args = {"scene": scene, "folder": folder, "point_hash": point_hash, "render": render, "replace": replace,
            "worker": get_worker().address}
    process = subprocess.Popen([sys.executable, "-c", "from hygromorph.sweep import point_main; point_main()"],
                               stdin=subprocess.PIPE, text=True)
    assert process.stdin is not None
    process.stdin.write(json.dumps(args))
    process.stdin.close()
    stopping_since = 0.0
    while True:
        try:
            code = process.wait(timeout=1.0)
            return code, point_state(Path(folder), point_hash)
        except subprocess.TimeoutExpired:
            pass
        if not stopping_since:
            try:
                stopped = stop.is_set()
            except Exception:  # the scheduler is unreachable for a moment: go on
                stopped = False
            if stopped:
                process.terminate()
                stopping_since = time.monotonic()
        elif time.monotonic() - stopping_since > STOP_GRACE_S:
            process.kill()


DASK_CONNECT_TIMEOUT_S = 5.0


def connect_dask(address: str, timeout: float = DASK_CONNECT_TIMEOUT_S) -> Any:
    """A distributed.Client of the scheduler at `address`; ClusterError if none answers within `timeout` s."""
    import asyncio
    import logging

    try:
        from distributed import Client
        from distributed.comm import parse_address
        from distributed.comm.addressing import parse_host_port
        from distributed.core import rpc
        from distributed.security import Security
    except ImportError as err:
        raise ClusterError(f"--dask needs the Python package distributed ({err}); `make setup` installs it") from None

    async def identity() -> dict[str, Any]:
        async with rpc(address, timeout=timeout,
                       connection_args=Security().get_connection_args("client")) as scheduler:
            return await scheduler.identity()

    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        scheme, location = parse_address(address)
        if scheme == "tcp":  # a refused connection fails at once here rather than after `timeout`
            socket.create_connection(parse_host_port(location), timeout=timeout).close()
        # a scheduler's handshake first: a Client that fails to connect lingers for seconds more
        reply = asyncio.run(asyncio.wait_for(identity(), timeout))
        if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
            raise ValueError(f"{address} is not a scheduler")
        return Client(address, timeout=timeout, set_as_default=False)
    except Exception as err:
        reason = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        raise ClusterError(f"--dask {address}: no Dask scheduler answered within {timeout:g} s ({reason[:120]}); "
                           "start one with `dask scheduler` and give the address it prints, e.g. tcp://HOST:8786") from None
    finally:
        quiet.setLevel(level)


class DaskRunner:
    """Points as tasks of a Dask cluster (one FreeFEM per worker thread), all submitted at once:
    the scheduler places them, and adaptive clusters see how much there is to do."""

    def __init__(self, client: Any) -> None:
        import uuid

        from distributed import Event

        self.client = client
        self.token = uuid.uuid4().hex[:12]
        self.stop_event = Event(f"hygromorph-stop-{self.token}", client=client)
        self.futures: dict[Any, Point] = {}
        self.cancelled: list[Ended] = []

    def has_room(self) -> bool:
        return True

    def busy(self) -> int:
        return len(self.futures) + len(self.cancelled)

    def running_count(self) -> int:
        """At most one point per worker thread runs; the others wait on the scheduler."""
        try:
            threads = sum(self.client.nthreads().values())
        except Exception:
            threads = len(self.futures)
        return min(len(self.futures), threads)

    def start(self, point: Point, folder: Path, render: bool, replace: bool) -> None:
        future = self.client.submit(_dask_point, point.scene, str(folder), point.hash, render, replace,
                                    self.stop_event.name, key=f"hygromorph-point-{point.hash[:16]}-{self.token}",
                                    pure=False)
        self.futures[future] = point

    def wait(self, timeout: float) -> list[Ended]:
        from distributed import wait

        ended, self.cancelled = self.cancelled, []
        if self.futures and not ended:
            try:
                with self.client.as_current():
                    wait(list(self.futures), timeout=timeout, return_when="FIRST_COMPLETED")
            except TimeoutError:
                pass
        for future in [f for f in self.futures if f.done()]:
            point = self.futures.pop(future)
            if future.status == "finished":
                code, state = future.result()
                ended.append((point, f"the point's process on the Dask worker exited with code {code} (see log.txt "
                              "and the worker's log)" if code else "", state))
            else:
                ended.append((point, f"its Dask task failed: {future.exception()!r}" if future.status == "error"
                              else "its Dask task was cancelled", ""))
        return ended

    def stop(self) -> None:
        """The running points get SIGTERM (from their task); those still queued are cancelled."""
        self.stop_event.set()

        def not_started(keys: list[str], dask_scheduler: Any = None) -> list[str]:
            return [k for k in keys if (ts := dask_scheduler.tasks.get(k)) is None or ts.state != "processing"]

        try:
            queued = set(self.client.run_on_scheduler(not_started, [f.key for f in self.futures]))
        except Exception:
            queued = set()
        cancel = [f for f in self.futures if f.key in queued]
        self.client.cancel(cancel)
        self.cancelled.extend((self.futures.pop(f), "its Dask task was cancelled", "") for f in cancel)

    def kill(self) -> list[Ended]:
        """Stopped points that did not end in time: their tasks are cancelled (each task kills its
        process STOP_GRACE_S after the stop)."""
        ended = self.wait(timeout=0)
        self.client.cancel(list(self.futures))
        ended.extend((point, "its Dask task was cancelled", "") for point in self.futures.values())
        self.futures.clear()
        return ended

    def close(self) -> None:
        if self.client is None:
            return
        try:
            if self.futures:  # only after an unexpected error in run_points
                self.stop_event.set()
                self.client.cancel(list(self.futures))
            self.client.close()
        except Exception:
            pass
        self.futures.clear()
        self.client = None


def open_runner(jobs: int | None = None, dask: str | None = None) -> LocalRunner | DaskRunner:
    """Where the points run, chosen here only: a Dask cluster (`dask`, a scheduler address) or
    `jobs` local processes. Connects at once: a scheduler that does not answer is a ClusterError."""
    if dask:
        return DaskRunner(connect_dask(dask))
    return LocalRunner(jobs)


def run_points(points: list[Point], out: Path, jobs: int | None = None, force: bool = False, render: bool = True,
               progress: ProgressLine | None = None, runner: LocalRunner | DaskRunner | None = None) -> Outcome:
    """Runs the pending points of `points` in folders out/<hash>, on `runner` (open_runner;
    default: `jobs` local processes at once), which is closed at the end.

    Points with the same hash run once. With `force` the finished points run again too, each in a
    staging folder that replaces its folder when it has finished. SIGINT or SIGTERM stop the
    running points (each one's FreeFEM is killed and its summary says "interrupted"; a forced rerun
    leaves the previous results) and launch no more. The caller holds the folder's lock (FolderLock).
    """
    from .run import write_atomic

    out = out.resolve()  # FreeFEM runs inside each point's folder: relative paths would point elsewhere
    runner = runner if runner is not None else open_runner(jobs)
    out.mkdir(parents=True, exist_ok=True)
    unique: dict[str, Point] = {}
    for point in points:
        unique.setdefault(point.hash, point)
    outcome = Outcome()
    todo: list[tuple[Point, bool]] = []
    for h, point in unique.items():
        recover_point(out / point.folder)
        state = point_state(out / point.folder, h)
        if state == "pending" or force:
            todo.append((point, state != "pending"))
        outcome.states[h] = "pending" if force else state  # a forced point counts as done once it is redone
    if todo:  # FreeFEM and the plugins of the points' scripts, checked once before any point is launched
        from .freefem import check_freefem
        from .run import script_for
        check_freefem(tuple(sorted({script_for(p.scene) for p, _ in todo})))
    progress = progress or ProgressLine(len(unique), enabled=False)
    owner = os.getpid()
    stop: dict[str, Any] = {"name": "", "at": 0.0, "sent": False}

    def on_signal(signum: int, _frame: Any) -> None:
        if os.getpid() != owner:
            return
        if not stop["name"]:
            stop["at"] = time.monotonic()
        stop["name"] = signal.Signals(signum).name

    def count(state: str) -> int:
        return sum(1 for s in outcome.states.values() if s == state)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        queue = list(todo)
        progress(count("converged"), count("failed"), 0, 0)
        while (queue and not stop["name"]) or runner.busy():
            while queue and runner.has_room() and not stop["name"]:
                point, replace = queue.pop(0)
                runner.start(point, out / point.folder, render, replace)
            if stop["name"] and not stop["sent"]:  # the signal handler only notes the signal
                stop["sent"] = True
                runner.stop()
            ended = runner.wait(timeout=1.0)
            if stop["sent"] and not ended and time.monotonic() - stop["at"] > STOP_GRACE_S:
                ended = runner.kill()
            for point, how, state in ended:
                folder = out / point.folder
                state = state or point_state(folder, point.hash)
                if state == "pending" and not stop["name"]:  # the process died without a summary
                    how = how or "the point's process ended without a summary; see log.txt"
                    folder.mkdir(parents=True, exist_ok=True)
                    write_atomic(folder / "summary.json", json.dumps(_failed_summary(point, how), indent=2) + "\n")
                    state = "failed"
                if how:
                    recover_point(folder)  # a forced rerun that died: drop its staging folder
                outcome.states[point.hash] = state
                outcome.ran += state != "pending"
            if ended:
                progress(count("converged"), count("failed"), runner.running_count(), outcome.ran)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        runner.close()
        progress.close()
    for h, point in unique.items():  # forced points that were not redone have their previous results
        if outcome.states[h] == "pending":
            outcome.states[h] = point_state(out / point.folder, h)
    outcome.converged, outcome.failed, outcome.pending = count("converged"), count("failed"), count("pending")
    outcome.stopped_by = stop["name"]
    return outcome


# ---------------------------------------------------------------- tables


def column_name(key: str, unit: str) -> str:
    suffix = UNIT_SUFFIX.get(unit, "")
    return key if not suffix or key.endswith("_" + suffix) else f"{key}_{suffix}"


def summary_columns(summary: dict[str, Any]) -> dict[str, Any]:
    """Every scalar output of a summary, vectors split into components, SI units in the names."""
    units = summary.get("units", {})
    row: dict[str, Any] = {}
    for key, value in summary.items():
        if key in NOT_OUTPUTS or isinstance(value, dict):
            continue
        unit = units.get(key, "")
        if isinstance(value, list):
            names = VECTOR_COLUMNS.get(key, tuple(f"{key}_{i}" for i in range(len(value))))
            for name, component in zip(names, value):
                row[column_name(name, unit)] = component
        else:
            row[column_name(key, unit)] = value
    return row


def point_row(values: dict[str, Any], out: Path, point_hash: str) -> dict[str, Any] | None:
    """The table row of a finished point (None while it is pending)."""
    folder = out / point_hash
    if point_state(folder, point_hash) == "pending":
        return None
    summary = json.loads((folder / "summary.json").read_text())
    row: dict[str, Any] = dict(values)
    row.update(summary_columns(summary))
    try:
        point = json.loads((folder / "point.json").read_text())
    except (OSError, ValueError):
        point = {}
    row["peak_rss_bytes"] = point.get("peak_rss_bytes")
    row["host"] = point.get("host")
    row["converged"] = bool(summary.get("converged"))
    row["error"] = summary.get("error") or ("" if summary.get("converged") else "not converged")
    row["warnings"] = "; ".join(summary.get("warnings", []))
    row["folder"] = point_hash
    return row


def build_table(out: Path, keys: list[str], entries: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per finished entry ({folder, values}) in the given order; columns in a fixed order."""
    rows = [row for e in entries if (row := point_row(e["values"], out, e["folder"])) is not None]
    extra: list[str] = []
    for row in rows:
        extra.extend(c for c in row if c not in keys and c not in CORE_COLUMNS and c not in TAIL_COLUMNS
                     and c not in extra)
    columns = [*keys, *CORE_COLUMNS, *extra, *TAIL_COLUMNS]
    return pd.DataFrame(rows, columns=columns)


def write_csv(table: pd.DataFrame, path: Path) -> None:
    from .outdir import write_atomic

    write_atomic(path, table.to_csv(index=False))


def write_manifest(out: Path, kind: str, source: Path, keys: list[str], entries: list[dict[str, Any]],
                   extra: dict[str, Any] | None = None) -> None:
    from .outdir import write_atomic

    manifest = {"kind": kind, "source": str(source), "keys": keys, "hygromorph_version": __version__,
                "points": entries, **(extra or {})}
    write_atomic(out / "sweep.json", json.dumps(manifest, indent=2) + "\n")


def read_manifest(out: Path) -> dict[str, Any]:
    path = out / "sweep.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SceneError(str(path), "not found", "give a folder written by `hygromorph sweep`") from None
    except ValueError as err:
        raise SceneError(str(path), f"not valid JSON: {err}") from None


def rebuild_table(out: Path) -> pd.DataFrame:
    """table.csv and table.png from the point folders and sweep.json (`hygromorph table DIR`)."""
    manifest = read_manifest(out)
    table = build_table(out, manifest["keys"], manifest["points"])
    write_csv(table, out / "table.csv")
    plot_table(table, manifest["keys"], out / "table.png")
    return table


def plot_table(table: pd.DataFrame, keys: list[str], path: Path) -> None:
    """Curvature, twist and pitch against keys[0]; one line per value of the other keys."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = table[table["converged"]] if len(table) else table
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    x_key, group_keys = keys[0], keys[1:]
    groups = data.groupby(group_keys, sort=True) if group_keys and len(data) else [((), data)]
    panels = ((("curvature_k1_per_m", "k1"), ("curvature_k2_per_m", "k2")), (("twist_per_m", "tau"),),
              (("helix_pitch_m", "pitch"),))
    titles = ("curvature (1/m)", "twist tau (1/m)", "helix pitch (mm)")
    for ax, columns, title in zip(axes, panels, titles):
        for i, (label, group) in enumerate(groups):
            group = group.sort_values(x_key)
            colour = f"C{i % 10}"
            label_text = ", ".join(f"{k}={v}" for k, v in zip(group_keys, label if isinstance(label, tuple) else (label,)))
            for j, (column, short) in enumerate(columns):
                scale = 1e3 if column.endswith("_m") and not column.endswith("per_m") else 1.0
                ax.plot(group[x_key], scale * group[column], marker="o", ms=3, color=colour,
                        linestyle="-" if j == 0 else "--",
                        label=(f"{short} {label_text}".strip() if len(columns) > 1 or label_text else None))
        ax.set_xlabel(x_key)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    save_figure(fig, path)


def save_figure(fig: Any, path: Path) -> None:
    """Writes a matplotlib figure to `path` atomically (never half a PNG) and closes it."""
    from .render import save_atomic

    save_atomic(fig, path, dpi=110)


def run_sweep(sweep: Sweep, out: Path, jobs: int | None = None, force: bool = False, quality: str | None = None,
              overrides: Iterable[str] = (), render: bool = True, progress: bool = True,
              dask: str | None = None) -> tuple[Outcome, pd.DataFrame]:
    """Plans (and checks) every point, runs the pending ones (on the Dask cluster at the scheduler
    address `dask`, else in `jobs` local processes), writes sweep.json, table.csv, table.png."""
    from .outdir import prepare_output

    points = plan_sweep(sweep, overrides, quality)
    runner = open_runner(jobs, dask)  # before anything is written: an unreachable scheduler launches nothing
    try:
        prepare_output(out)
        entries = [{"folder": p.folder, "values": p.values} for p in points]
        with FolderLock(out):
            write_manifest(out, "sweep", sweep.source, sweep.keys, entries,
                           {"base": str(sweep.base), "quality": quality or sweep.quality, "overrides": list(overrides)})
            line = ProgressLine(len({p.hash for p in points}), enabled=progress)
            outcome = run_points(points, out, force=force, render=render, progress=line, runner=runner)
            return outcome, rebuild_table(out)
    finally:
        runner.close()

