"""Inverse design (hygromorph.design): the reduced model's search, a coarse grid over the box and
a bounded Levenberg-Marquardt from its best points (finite differences, numpy only)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from .problem import GRID, OUTPUTS, REDUCED_OUTPUTS, STARTS, Problem

# ---------------------------------------------------------------- the reduced model's search


def outputs_of(summary: Mapping[str, Any]) -> dict[str, float]:
    """The design outputs of a summary (a 3D run's or the reduced model's); NaN where it has none."""
    out = {}
    for column, (key, index) in OUTPUTS.items():
        value = summary.get(key)
        if index is not None:
            value = value[index] if isinstance(value, list) and len(value) > index else None
        out[column] = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan
    return out


def reduced_outputs(problem: Problem, x: np.ndarray) -> dict[str, float]:
    from ..reduced import estimate

    try:
        outputs = outputs_of(estimate(problem.scene(x)))
    except Exception:  # a load the swelling law cannot take, a scene that does not resolve: no shape
        return {c: math.nan for c in OUTPUTS}
    return {c: (v if c in REDUCED_OUTPUTS else math.nan) for c, v in outputs.items()}


def cost(r: np.ndarray) -> float:
    return float(r @ r) if np.all(np.isfinite(r)) else math.inf


def jacobian(fun: Callable[[np.ndarray], np.ndarray], u: np.ndarray, r: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Forward (backward at the upper bound) differences of fun at u in box coordinates."""
    J = np.zeros((len(r), len(u)))
    for i in range(len(u)):
        step = h if u[i] + h <= 1.0 else -h
        v = u.copy()
        v[i] += step
        J[:, i] = (fun(v) - r) / step
    return J


def bounded_step(J: np.ndarray, r: np.ndarray, u: np.ndarray, damping: float = 0.0,
                 lo: Any = 0.0, hi: Any = 1.0) -> np.ndarray:
    """The (damped) least-squares step du minimising |r + J du| within lo <= u + du <= hi: keys on
    a bound that the descent pushes outwards are held there."""
    g = J.T @ r
    free = ~(((u <= lo) & (g > 0)) | ((u >= hi) & (g < 0)))
    du = np.zeros_like(u)
    if free.any():
        Jf = J[:, free]
        if damping:
            A = Jf.T @ Jf
            du[free] = np.linalg.solve(A + damping * np.diag(np.diag(A) + 1e-12), -Jf.T @ r)
        else:
            du[free] = np.linalg.lstsq(Jf, -r, rcond=1e-10)[0]
    return np.clip(u + du, lo, hi) - u


def levenberg_marquardt(fun: Callable[[np.ndarray], np.ndarray], u: np.ndarray, good: float = 1e-16,
                        max_iter: int = 40, lo: Any = 0.0, hi: Any = 1.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Accepted iterates (u, residual) of a Levenberg-Marquardt within lo <= u <= hi from u, until cost <= good."""
    r = fun(u)
    path = [(u, r)]
    damping = 1e-3
    for _ in range(max_iter):
        if cost(r) <= good:
            break
        J = jacobian(fun, u, r)
        if not np.all(np.isfinite(J)):
            break
        for _ in range(12):
            du = bounded_step(J, r, u, damping, lo, hi)
            trial = fun(u + du)
            if cost(trial) < cost(r):
                break
            damping *= 10.0
        else:
            break
        shrink = cost(r) - cost(trial)
        u, r, damping = u + du, trial, max(damping / 10.0, 1e-9)
        path.append((u, r))
        if np.abs(du).max() < 1e-9 or shrink < 1e-14 * max(cost(r), 1e-30):
            break
    return path


@dataclass
class ReducedSearch:
    """The reduced model's answer (box coordinates), its residual and Jacobian, its path and its grid."""

    u: np.ndarray
    r: np.ndarray
    J: np.ndarray
    path: list[tuple[np.ndarray, dict[str, float], float]]  # (parameters, outputs, wall s: the search's, on the last)
    grid: list[tuple[np.ndarray, float]]  # (parameters, largest error) per grid point
    wall_s: float
    fun: Callable[[np.ndarray], np.ndarray] | None = None  # the reduced model's errors at box coordinates (cached)


def search_reduced(problem: Problem) -> ReducedSearch:
    """A coarse grid over the box, then bounded Levenberg-Marquardt from its best points, on the
    targets the reduced model gives (the box's centre when it gives none)."""
    start = time.monotonic()
    rows = [i for i, c in enumerate(problem.targets) if c in REDUCED_OUTPUTS]
    cache: dict[tuple[float, ...], dict[str, float]] = {}

    def outputs(u: np.ndarray) -> dict[str, float]:
        x = problem.lo + np.clip(u, 0.0, 1.0) * (problem.hi - problem.lo)
        key = tuple(np.round(x, 12))
        if key not in cache:
            cache[key] = reduced_outputs(problem, x)
        return cache[key]

    def fun(u: np.ndarray) -> np.ndarray:
        return problem.residual(outputs(u))[rows]

    n = len(problem.keys)
    axes = np.linspace(0.0, 1.0, GRID.get(n, 3))
    mesh = np.stack(np.meshgrid(*([axes] * n), indexing="ij"), axis=-1).reshape(-1, n)
    scored = [(cost(fun(u)) if rows else 0.0, u) for u in mesh]
    grid = [(problem.lo + u * (problem.hi - problem.lo), float(np.nanmax(np.abs(problem.residual(outputs(u))), initial=0)))
            for _, u in scored] if rows else []
    if not rows:
        u = np.full(n, 0.5)
        x = problem.x(u)
        return ReducedSearch(problem.u(x), np.zeros(0), np.zeros((0, n)), [(x, outputs(problem.u(x)), 0.0)], grid,
                             time.monotonic() - start)
    best_path: list[tuple[np.ndarray, np.ndarray]] = []
    good = len(rows) * (1e-3 * problem.tol) ** 2  # far below the tolerance: the 3D runs correct the rest
    for _, u in sorted(scored, key=lambda s: s[0])[:STARTS]:
        path = levenberg_marquardt(fun, u, good)
        if not best_path or cost(path[-1][1]) < cost(best_path[-1][1]):
            best_path = path
        if cost(best_path[-1][1]) <= good:
            break
    u = problem.u(problem.x(best_path[-1][0]))  # rounded as the 3D points will be
    r = fun(u)
    J = jacobian(fun, u, r, h=1e-3)
    wall = time.monotonic() - start
    steps = [(problem.x(p), outputs(p), math.nan) for p, _ in best_path[:-1]] + [(problem.x(u), outputs(u), wall)]
    return ReducedSearch(u, r, J, steps, grid, wall, fun)
