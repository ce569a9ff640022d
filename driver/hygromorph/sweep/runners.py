"""Running points: on this machine (LocalRunner) or on a Dask cluster (DaskRunner), and a whole sweep.

Points run in separate processes, one FreeFEM each, on this machine (`jobs` at once) or on a
Dask cluster (`dask`, a scheduler address: each task starts the same point process on its
worker, which writes into the shared output folder); SIGINT or SIGTERM stops them all (their
summaries say "interrupted"; points still queued on the cluster are cancelled) and the table is
written for what is finished.
"""
from __future__ import annotations

import json
import multiprocessing
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_for
from pathlib import Path
from typing import Any, Iterable

import pandas as pd

from .points import ClusterError, FolderLock, _failed_summary, _point_process, point_state, recover_point
from .spec import Point, Sweep, plan_sweep
from .tables import rebuild_table, write_manifest

STOP_GRACE_S = 30.0  # how long stopped points get to write their summaries before being killed


@dataclass
class Outcome:
    """What `run_points` did: counts of points by state, and the signal that stopped it, if any."""

    converged: int = 0
    failed: int = 0
    pending: int = 0
    ran: int = 0
    stopped_by: str = ""
    states: dict[str, str] = field(default_factory=dict)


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
    from ..run import mark_interrupted, write_atomic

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
        from ..freefem import check_freefem
        from ..run import script_for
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
                elif state == "pending":  # stopped before it could record the signal (killed in C code, e.g. gmsh)
                    mark_interrupted(folder, stop["name"])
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


def run_sweep(sweep: Sweep, out: Path, jobs: int | None = None, force: bool = False, quality: str | None = None,
              overrides: Iterable[str] = (), render: bool = True, progress: bool = True,
              dask: str | None = None) -> tuple[Outcome, pd.DataFrame]:
    """Plans (and checks) every point, runs the pending ones (on the Dask cluster at the scheduler
    address `dask`, else in `jobs` local processes), writes sweep.json, table.csv, table.png."""
    from ..outdir import prepare_output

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
