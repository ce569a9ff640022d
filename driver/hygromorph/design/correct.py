"""Inverse design (hygromorph.design): the 3D runs, points of a sweep folder, and the Broyden
(secant) steps on their outputs from the reduced model's answer."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .problem import MIN_STEP, OUTPUTS, Problem
from .search import ReducedSearch, bounded_step, cost, levenberg_marquardt, outputs_of

# ---------------------------------------------------------------- 3D runs: points of a sweep folder


@dataclass
class Iterate:
    """One row of design.csv."""

    stage: str
    x: np.ndarray
    outputs: dict[str, float]
    r: np.ndarray
    wall_s: float = math.nan
    cached: bool = False
    converged: bool = True
    error: str = ""
    folder: str = ""


class Runs3D:
    """The design's 3D runs: points planned and run by the sweep machinery in `out`, one folder per
    resolved scene's hash (a point already finished there is read, not run); sweep.json lists them."""

    def __init__(self, problem: Problem, out: Path, jobs: int | None, render: bool, source: Path | None) -> None:
        self.problem, self.out, self.jobs, self.render, self.source = problem, out, jobs, render, source
        self.entries: list[dict[str, Any]] = []
        self.ran = 0

    @property
    def count(self) -> int:
        return len(self.entries)

    def __call__(self, xs: list[np.ndarray], stage: str) -> list[Iterate]:
        from ..sweep import plan, point_state, run_points, write_manifest

        problem = self.problem
        points = plan(problem.raw, [problem.values(x) for x in xs], (), problem.name)
        pending = {p.hash for p in points if point_state(self.out / p.folder, p.hash) == "pending"}
        for p in points:
            if p.folder not in {e["folder"] for e in self.entries}:
                self.entries.append({"folder": p.folder, "values": p.values})
        write_manifest(self.out, "design", self.source or Path(problem.name), problem.keys, self.entries,
                       {"targets": problem.targets, "bounds": {k: [lo, hi] for k, lo, hi in
                                                               zip(problem.keys, problem.lo, problem.hi)}})
        outcome = run_points(points, self.out, jobs=self.jobs, render=self.render)
        self.ran += len(pending)
        if outcome.stopped_by:
            raise _Stopped(outcome.stopped_by)
        done = []
        for x, p in zip(xs, points):
            try:
                summary = json.loads((self.out / p.folder / "summary.json").read_text())
            except (OSError, ValueError):
                summary = {"converged": False, "error": "no summary.json"}
            ok = bool(summary.get("converged"))
            outputs = outputs_of(summary) if ok else {c: math.nan for c in OUTPUTS}
            done.append(Iterate(stage, x, outputs, problem.residual(outputs), float(summary.get("wall_s") or math.nan),
                                p.hash not in pending, ok, "" if ok else str(summary.get("error") or "not converged"),
                                p.folder))
        return done


class _Stopped(Exception):
    """SIGINT or SIGTERM stopped a 3D run (its point is resumed when the design runs again)."""


def worst(r: np.ndarray) -> float:
    return float(np.abs(r).max()) if len(r) and np.all(np.isfinite(r)) else math.inf


def correct_3d(problem: Problem, search: ReducedSearch, runs: Runs3D, max_runs: int,
               log: Callable[[str], None]) -> tuple[str, list[Iterate]]:
    """Broyden steps on the 3D outputs from the reduced model's answer, within the box and a trust
    region. Ends 'reached' (every error within tol), 'budget' (max_runs 3D points), 'unreachable' (no
    step within the box improves: the nearest shape) or 'failed' (the first 3D run failed)."""
    history: list[Iterate] = []

    def run(us: list[np.ndarray], stage: str) -> list[Iterate]:
        done = runs([problem.x(u) for u in us], stage)
        for it in done:
            history.append(it)
            log(f"design: 3D run {runs.count}/{max_runs} at {_where(problem, it.x)}: "
                + (f"largest error {100 * worst(it.r):.3g} %" if it.converged else f"failed ({it.error})")
                + (" (finished before)" if it.cached else ""))
        return done

    u = search.u
    (first,) = run([u], "3d")
    if not np.all(np.isfinite(first.r)):
        return "failed", history
    n = len(u)
    if search.J.shape[0] == len(problem.targets):
        J = search.J.copy()
    else:  # a target the reduced model does not give: the first Jacobian from 3D differences (runs at once)
        h = 0.05
        steps = [np.where(np.arange(n) == i, h if u[i] + h <= 1 else -h, 0.0) for i in range(n)]
        if runs.count + n > max_runs:
            return "budget", history
        probes = run([problem.u(problem.x(u + s)) for s in steps], "3d-fd")
        if not all(np.all(np.isfinite(p.r)) for p in probes):
            return "failed", history
        J = np.stack([(p.r - first.r) / (problem.u(p.x) - u)[i] for i, p in enumerate(probes)], axis=1)
    # With the reduced model: the 3D errors are modelled as the reduced model's plus a discrepancy,
    # its value at the best 3D point plus B (u - u_best), B updated by Broyden's (good) formula
    # from B = 0 (the first step is Newton's with the reduced model's Jacobian). Each step minimises
    # that model (Levenberg-Marquardt on the reduced model) within the box and the trust region.
    # Without it (a target it does not give): Broyden steps on the 3D errors from J.
    red = search.fun if search.J.shape[0] == len(problem.targets) else None
    B = np.zeros((len(problem.targets), n))
    best, best_u, radius = first, u, 0.5
    gap = best.r - red(u) if red else None
    good = len(problem.targets) * (1e-2 * problem.tol) ** 2
    while True:
        if worst(best.r) <= problem.tol:
            return "reached", history
        if runs.count >= max_runs:
            return "budget", history
        lo, hi = np.maximum(best_u - radius, 0.0), np.minimum(best_u + radius, 1.0)
        if red:
            at, offset, slope = best_u.copy(), gap, B.copy()
            path = levenberg_marquardt(lambda v: red(v) + offset + slope @ (v - at), best_u, good, lo=lo, hi=hi)
            du = path[-1][0] - best_u
        else:
            du = bounded_step(J, best.r, best_u, lo=lo, hi=hi)
        new_u = problem.u(problem.x(best_u + du))
        s = new_u - best_u
        if np.abs(s).max() < MIN_STEP:
            return "unreachable", history
        (trial,) = run([new_u], "3d")
        if np.all(np.isfinite(trial.r)):
            if red:
                new_gap = trial.r - red(new_u)
                B = B + np.outer((new_gap - gap) - B @ s, s) / float(s @ s)
            else:
                J = J + np.outer((trial.r - best.r) - J @ s, s) / float(s @ s)  # Broyden's (good) update
            if cost(trial.r) < cost(best.r):
                best, best_u = trial, new_u
                gap = new_gap if red else None
                radius = min(1.0, 2.0 * radius)
                continue
            radius /= 2.0
        else:
            radius /= 4.0
        if radius < MIN_STEP:
            return "unreachable", history


def _where(problem: Problem, x: np.ndarray) -> str:
    return ", ".join(f"{k}={v:.6g}" for k, v in problem.values(x).items())
