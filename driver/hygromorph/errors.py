"""The exceptions of hygromorph: one base class, one subclass per way a run or a sweep can end badly.

    HygromorphError         the base; catch it to catch everything below
      SceneError            bad input: a scene or sweep key to change (schema.py); nothing was launched
      FreeFemError          FreeFEM or a plugin missing, or FreeFEM failed (freefem.py)
      OutputError           the output folder cannot take the results: not writable, a full disk (outdir.py)
      SweepError            a sweep cannot run: its folder is busy (sweep.py)
        ClusterError        --dask / dask= names no scheduler that answers
      ResultError           a folder that holds no run (no summary.json), or a file a run did not write
      NotConverged          the solver did not converge; `.result` holds what was computed
      Interrupted           stopped by SIGINT / SIGTERM; `.result` holds what was computed

`str(err)` is the text the CLI prints after "hygromorph: error: " (or "hygromorph: error in
scene: " for a SceneError). This module imports nothing, so that every other one can use it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .api import Result


class HygromorphError(Exception):
    """Base of every error hygromorph raises on purpose; the message says what to change.

    `result` is the Result of the run folder the error is about, when there is one (what was
    computed before the run stopped), else None.
    """

    result: Result | None = None


class ResultError(HygromorphError):
    """A folder that holds no run (no summary.json), or a file the run did not write."""


class NotConverged(HygromorphError):
    """The solver did not converge (the CLI's exit code 3); `result` holds what was computed."""

    def __init__(self, message: str, result: Result) -> None:
        super().__init__(message)
        self.result = result


class Interrupted(HygromorphError):
    """Stopped by SIGINT or SIGTERM (the CLI's exit codes 130 and 143); what was computed is kept.

    `signal` is "SIGINT" or "SIGTERM"; `result` is the run's Result (None for a sweep, or when the
    run was stopped before it wrote anything); `table` is a sweep's table of its finished points.
    """

    def __init__(self, message: str, signal: str, result: Result | None = None, table: Any = None) -> None:
        super().__init__(message)
        self.signal = signal
        self.result = result
        self.table = table
