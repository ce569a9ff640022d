"""Inverse design: the scene parameters that give a target shape (`hygromorph design`, docs/design.md).

    hygromorph design cases/fig5a.toml --target helix_pitch=0.002 --target helix_radius=0.003 \\
        --vary layers.top.fiber_angle=30:90 --vary geometry.width=0.0005:0.003 --out results/design

Targets are outputs of a run's summary in SI units, named as the sweep table's columns
(`helix_pitch_m`, `curvature_k1_per_m`, `tip_uz_m`, ...), as summary.json's keys (`helix_pitch`,
`twist`, `turns`) or as a component of a summary vector (`curvature[0]`, `tip_displacement[2]`).
Each varied key is a real-valued scene key with bounds LO:HI.

Two stages, both minimising the relative errors (output - target) / |target| over the box:
  1. the reduced model (reduced.estimate, milliseconds, no FreeFEM): a coarse grid over the box,
     then a bounded Levenberg-Marquardt from its best points (finite differences, numpy only);
  2. 3D runs from the reduced model's answer: Broyden (secant) steps on the 3D outputs, with the
     reduced model's Jacobian as the first one, each step a least-squares step within the bounds
     and a trust region, until every error is within `tol` or `max_runs` 3D runs were made.
The 3D runs are points of the sweep machinery (hygromorph.sweep): the output folder is a sweep
folder, one folder per point named by the resolved scene's hash, so an interrupted design run
again replays its iterates from the finished points and never runs a point twice.

Output folder: design.csv (one row per iterate), design.png, design.json (the answer and how
the design ended), sweep.json and the point folders (`hygromorph table DIR` builds table.csv).
"""
from __future__ import annotations

import copy
import difflib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Union

import numpy as np
import pandas as pd

from .errors import HygromorphError, Interrupted
from .scene import apply_overrides, load_scene_file, resolve, set_dotted
from .schema import SceneError

PathLike = Union[str, os.PathLike]

# The outputs a design can aim at: sweep table column -> (summary key, component or None)
OUTPUTS: dict[str, tuple[str, int | None]] = {
    "helix_pitch_m": ("helix_pitch", None), "helix_radius_m": ("helix_radius", None), "turns": ("turns", None),
    "twist_per_m": ("twist", None), "curvature_k1_per_m": ("curvature", 0), "curvature_k2_per_m": ("curvature", 1),
    "width_curvature_per_m": ("width_curvature", None), "tip_ux_m": ("tip_displacement", 0),
    "tip_uy_m": ("tip_displacement", 1), "tip_uz_m": ("tip_displacement", 2), "axial_width_m": ("axial_width", None),
    "elastic_energy_J": ("elastic_energy", None), "min_det_F": ("min_det_F", None), "max_strain": ("max_strain", None),
}
REDUCED_OUTPUTS = {"helix_pitch_m", "helix_radius_m", "turns", "twist_per_m", "curvature_k1_per_m", "curvature_k2_per_m",
                   "width_curvature_per_m", "tip_ux_m", "tip_uy_m", "tip_uz_m", "axial_width_m"}
ALIASES: dict[str, str] = {}
for _column, (_key, _index) in OUTPUTS.items():
    ALIASES[_column] = _column
    ALIASES[_key if _index is None else f"{_key}[{_index}]"] = _column
    ALIASES[_column.removesuffix("_per_m").removesuffix("_m").removesuffix("_J")] = _column

GRID = {1: 9, 2: 7, 3: 5, 4: 4}  # grid points per varied key of the reduced model's coarse grid
STARTS = 3  # the best grid points the reduced search starts from
DIGITS = 6  # significant digits of a varied value (the points' scenes, their hashes, the table)
MIN_STEP = 1e-4  # a step shorter than this (in box units) is a stall: the box holds nothing better
DEFAULT_MAX_RUNS = 8


class TargetUnreachable(HygromorphError):
    """The targets are not met within the ranges (the CLI's exit code 3): `nearest` holds the best
    shape found and its parameters, `table` the design's table."""

    def __init__(self, message: str, table: pd.DataFrame, nearest: dict[str, Any]) -> None:
        super().__init__(message)
        self.table = table
        self.nearest = nearest


@dataclass
class Problem:
    """A design: the base scene (raw, overrides applied), the targets and the box of the varied keys."""

    raw: dict[str, Any]
    name: str
    targets: dict[str, float]
    keys: list[str]
    lo: np.ndarray
    hi: np.ndarray
    tol: float = 0.01
    scale: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def x(self, u: np.ndarray) -> np.ndarray:
        """Parameters of box coordinates u in [0, 1]^n, rounded to DIGITS significant digits."""
        return np.array([float(f"{v:.{DIGITS}g}") for v in self.lo + np.clip(u, 0.0, 1.0) * (self.hi - self.lo)])

    def u(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, float) - self.lo) / (self.hi - self.lo)

    def values(self, x: np.ndarray) -> dict[str, float]:
        return {key: float(v) for key, v in zip(self.keys, x)}

    def scene(self, x: np.ndarray) -> dict[str, Any]:
        raw = copy.deepcopy(self.raw)
        for key, value in self.values(x).items():
            set_dotted(raw, key, value)
        return resolve(raw)

    def residual(self, outputs: Mapping[str, float]) -> np.ndarray:
        """Relative errors (output - target) / scale, in the order of `targets`; NaN for a missing output."""
        return np.array([(outputs.get(c, math.nan) - t) / s for (c, t), s in zip(self.targets.items(), self.scale)])


# ---------------------------------------------------------------- arguments


def output_column(name: str) -> str:
    """The table column of an output name (a column, a summary key, or key[i]); SceneError if none."""
    column = ALIASES.get(name.strip())
    if column is None:
        close = difflib.get_close_matches(name, list(ALIASES), n=1)
        raise SceneError(f"--target {name}", "not an output a design can aim at",
                         (f"did you mean '{close[0]}'? " if close else "") + "one of: " + ", ".join(OUTPUTS))
    return column


def parse_targets(items: Iterable[str] | Mapping[str, float]) -> dict[str, float]:
    """--target NAME=VALUE texts (or a mapping of names to values) -> {column: value} (SI units)."""
    pairs = list(items.items()) if isinstance(items, Mapping) else []
    if not isinstance(items, Mapping):
        for text in items:
            if "=" not in text:
                raise SceneError(f"--target {text}", "a target reads NAME=VALUE", "e.g. --target helix_pitch=0.002 (SI units)")
            name, _, value = text.partition("=")
            pairs.append((name, value))
    targets: dict[str, float] = {}
    for name, value in pairs:
        column = output_column(str(name))
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = math.nan
        if not math.isfinite(number):
            raise SceneError(f"--target {name}", f"{value!r} is not a finite number", "give the value in SI units, e.g. 0.002")
        if column in targets:
            raise SceneError(f"--target {name}", "given twice", "give each output once")
        targets[column] = number
    if not targets:
        raise SceneError("--target", "no target", "e.g. --target helix_pitch=0.002 --target helix_radius=0.003")
    return targets


def parse_vary(items: Iterable[str] | Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """--vary KEY=LO:HI texts (or a mapping of keys to (LO, HI)) -> {key: (lo, hi)}."""
    pairs: list[tuple[str, Any]] = list(items.items()) if isinstance(items, Mapping) else []
    if not isinstance(items, Mapping):
        for text in items:
            key, _, spec = text.partition("=")
            if not _ or spec.count(":") != 1:
                raise SceneError(f"--vary {text}", "a varied key reads KEY=LO:HI", "e.g. --vary layers.top.fiber_angle=30:90")
            pairs.append((key, tuple(spec.split(":"))))
    box: dict[str, tuple[float, float]] = {}
    for key, bounds in pairs:
        key = key.strip()
        try:
            lo, hi = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise SceneError(f"--vary {key}", f"bounds {bounds!r} are not two numbers LO:HI",
                             "e.g. --vary geometry.width=0.0005:0.003") from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SceneError(f"--vary {key}", "bounds must be finite numbers")
        if lo >= hi:
            raise SceneError(f"--vary {key}", f"LO = {lo:g} is not below HI = {hi:g}", "give LO:HI with LO < HI")
        if key in box:
            raise SceneError(f"--vary {key}", "given twice", "vary each key once")
        box[key] = (lo, hi)
    if not box:
        raise SceneError("--vary", "nothing is varied", "e.g. --vary layers.top.fiber_angle=30:90")
    return box


def make_problem(raw: dict[str, Any], targets: dict[str, float], box: dict[str, tuple[float, float]],
                 overrides: Iterable[str] = (), quality: str | None = None, tol: float = 0.01) -> Problem:
    """Checks every key and both bounds of each (the scene at each corner of the box resolves) before anything runs."""
    if not 0 < tol < 1:
        raise SceneError("--tol", f"{tol:g} is not a relative tolerance", "give 0 < tol < 1, e.g. 0.01 for 1 %")
    assignments = [*([f'mesh.quality="{quality}"'] if quality else []), *overrides]
    base = apply_overrides(raw, assignments)
    problem = Problem(base, str(base.get("name", "design")), targets, list(box),
                      np.array([b[0] for b in box.values()]), np.array([b[1] for b in box.values()]), tol)
    n = len(problem.keys)
    corners = [np.array([(i >> j) & 1 for j in range(n)], float) for i in range(2 ** n)] if n <= 4 else \
        [np.eye(n)[i] * side for i in range(n) for side in (0.0, 1.0)]
    for corner in corners:
        try:
            problem.scene(problem.x(corner))
        except SceneError as err:
            where = ", ".join(f"{k}={v:g}" for k, v in problem.values(problem.x(corner)).items())
            raise SceneError(err.key, f"{err.message} (at the corner {where} of the --vary box)",
                             err.hint or "narrow the --vary range") from None
    resolved = problem.scene(problem.x(np.zeros(n)))
    for key in problem.keys:
        node: Any = resolved
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, float):
            raise SceneError(f"--vary {key}", "not a real-valued scene key" if node is not None else "unknown scene key",
                             "vary a key whose value is a number with a unit, e.g. geometry.width (see `hygromorph keys`)")
    # errors relative to |target|; a target of 0: to the output's magnitude at the box's centre
    centre = reduced_outputs(problem, problem.x(np.full(n, 0.5)))
    problem.scale = np.array([abs(t) if t else (abs(centre[c]) if math.isfinite(centre[c]) and centre[c] else 1.0)
                              for c, t in targets.items()])
    return problem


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
    from .reduced import estimate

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
        from .sweep import plan, point_state, run_points, write_manifest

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


# ---------------------------------------------------------------- design.csv, design.png, design.json


def design_table(problem: Problem, rows: list[Iterate]) -> pd.DataFrame:
    targets = list(problem.targets)
    outputs = [*targets, *(c for c in OUTPUTS if c not in problem.targets)]
    records = []
    for i, it in enumerate(rows):
        record: dict[str, Any] = {"iterate": i, "stage": it.stage, **problem.values(it.x)}
        record.update({c: it.outputs.get(c, math.nan) for c in outputs})
        record.update({f"error_{c}": float(e) for c, e in zip(targets, it.r)})
        record.update({"max_error": worst(it.r), "wall_s": it.wall_s, "cached": it.cached, "converged": it.converged,
                       "error": it.error, "folder": it.folder})
        records.append(record)
    return pd.DataFrame(records, columns=["iterate", "stage", *problem.keys, *outputs, *(f"error_{c}" for c in targets),
                                          "max_error", "wall_s", "cached", "converged", "error", "folder"])


def plot_design(problem: Problem, table: pd.DataFrame, grid: list[tuple[np.ndarray, float]], path: Path) -> None:
    """Left: the iterates in the plane of the first two varied keys (one: error against the key)
    over the reduced model's largest error on its grid; right: largest error against iterate."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .sweep import save_figure

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    stages = {"reduced": ("C0", "o"), "3d": ("C3", "s"), "3d-fd": ("C1", "^")}
    keys = problem.keys
    g = np.array([x for x, _ in grid]) if grid else np.zeros((0, len(keys)))
    e = np.array([100 * err for _, err in grid])
    if len(keys) == 1:
        if len(g):
            left.semilogy(g[:, 0], np.maximum(e, 1e-6), color="0.6", label="reduced model (grid)")
        for stage, (colour, marker) in stages.items():
            rows = table[table["stage"] == stage]
            left.semilogy(rows[keys[0]], np.maximum(100 * rows["max_error"], 1e-6), marker, color=colour, label=stage)
        left.set_ylabel("largest error (%)")
    else:
        if len(g):
            points = left.scatter(g[:, 0], g[:, 1], c=np.log10(np.maximum(e, 1e-3)), cmap="Greys", s=60, marker="s")
            fig.colorbar(points, ax=left, label="log10 largest error (%), reduced model")
        for stage, (colour, marker) in stages.items():
            rows = table[table["stage"] == stage]
            if len(rows):
                left.plot(rows[keys[0]], rows[keys[1]], marker=marker, color=colour, ms=5,
                          linestyle="-" if stage != "3d-fd" else "none", label=stage)
        for _, row in table[table["stage"] != "reduced"].iterrows():
            left.annotate(str(row["iterate"]), (row[keys[0]], row[keys[1]]), fontsize=7, xytext=(3, 3),
                          textcoords="offset points")
        left.set_ylabel(keys[1])
        left.set_ylim(problem.lo[1], problem.hi[1])
    left.set_xlim(problem.lo[0], problem.hi[0])
    left.set_xlabel(keys[0])
    left.set_title("iterates")
    left.legend(fontsize=7)
    for stage, (colour, marker) in stages.items():
        rows = table[table["stage"] == stage]
        if len(rows):
            right.semilogy(rows["iterate"], np.maximum(100 * rows["max_error"].replace(np.inf, np.nan), 1e-6), marker,
                           color=colour, linestyle="-", label=stage)
    right.axhline(100 * problem.tol, color="k", linestyle=":", label=f"tolerance {100 * problem.tol:g} %")
    right.set_xlabel("iterate")
    right.set_ylabel("largest relative error to the targets (%)")
    right.set_title("error")
    right.grid(True, alpha=0.3)
    right.legend(fontsize=7)
    save_figure(fig, path)


def _shape(problem: Problem, it: Iterate) -> str:
    return ", ".join(f"{c} = {it.outputs.get(c, math.nan):.4g} (target {t:.4g}, {100 * e:+.2f} %)"
                     for (c, t), e in zip(problem.targets.items(), it.r))


def _at_bounds(problem: Problem, x: np.ndarray) -> str:
    notes = [f"{k} at its {'lower' if v <= lo else 'upper'} bound" for k, v, lo, hi in
             zip(problem.keys, x, problem.lo, problem.hi) if v <= lo or v >= hi]
    return f" ({', '.join(notes)})" if notes else ""


# ---------------------------------------------------------------- the design


def run_design(scene: Any, targets: Iterable[str] | Mapping[str, float], vary: Iterable[str] | Mapping[str, tuple[float, float]],
               out: PathLike, *, quality: str | None = None, overrides: Iterable[str] = (), tol: float = 0.01,
               max_runs: int = DEFAULT_MAX_RUNS, jobs: int | None = None, render: bool = True,
               progress: bool | Callable[[str], None] = False) -> pd.DataFrame:
    """Finds the values of the varied keys that give the targets; returns design.csv's table
    (table.attrs["design"] is design.json: the answer, the status, the number of 3D runs).

    `scene`: a scene file, a raw dict or an api.Scene; `targets`: "NAME=VALUE" texts or {name:
    value} (SI units); `vary`: "KEY=LO:HI" texts or {key: (lo, hi)}; `max_runs`: 3D runs at most
    (0: the reduced model only). Raises SceneError (bad input, before anything runs),
    TargetUnreachable (carrying .table and .nearest), Interrupted (carrying .table), FreeFemError,
    OutputError or SweepError (the folder is busy).
    """
    from .outdir import prepare_output, user_path, write_atomic
    from .sweep import FolderLock, write_csv

    source: Path | None = None
    if isinstance(scene, Mapping):
        raw = copy.deepcopy(dict(scene))
    elif hasattr(scene, "data") and isinstance(getattr(scene, "data"), dict):  # api.Scene
        raw, source = copy.deepcopy(scene.data), getattr(scene, "source", None)
    else:
        source = user_path(scene)
        raw = load_scene_file(source)
    if isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 0:
        raise SceneError("--max-runs", f"{max_runs!r} is not a number of 3D runs", "give 0 (reduced model only) or more")
    if jobs is not None and jobs < 1:
        raise SceneError("--jobs", f"{jobs} is not a number of processes", "give 1 or more")
    problem = make_problem(raw, parse_targets(targets), parse_vary(vary), list(overrides), quality, tol)
    log: Callable[[str], None] = progress if callable(progress) else \
        (lambda text: print(text, file=sys.stderr, flush=True)) if progress else (lambda text: None)
    folder = user_path(out)
    prepare_output(folder)

    search = search_reduced(problem)
    rows = [Iterate("reduced", x, o, problem.residual(o), w) for x, o, w in search.path]
    log(f"design: reduced model ({search.wall_s:.1f} s): {_where(problem, rows[-1].x)}, largest error "
        f"{100 * worst(rows[-1].r):.3g} %" if search.J.size else "design: no target the reduced model gives: "
        "3D runs from the box's centre")
    status, stopped = "reduced only", ""
    runs = Runs3D(problem, folder, jobs, render, source)
    with FolderLock(folder):
        if max_runs:
            try:
                status, done = correct_3d(problem, search, runs, max_runs, log)
            except _Stopped as err:
                status, stopped, done = "interrupted", str(err), []
            rows += done
        table = design_table(problem, rows)
        three_d = [it for it in rows if it.stage != "reduced" and np.all(np.isfinite(it.r))]
        candidates = three_d or ([rows[-1]] if not max_runs else [])
        best = min(candidates, key=lambda it: cost(it.r)) if candidates else None
        if status == "reduced only" and best is not None:
            status = "reached" if worst(best.r) <= problem.tol else "unreachable"
        result: dict[str, Any] = {
            "status": status, "targets": problem.targets, "tolerance": problem.tol,
            "vary": {k: [float(lo), float(hi)] for k, lo, hi in zip(problem.keys, problem.lo, problem.hi)},
            "answer": problem.values(best.x) if best else None,
            "outputs": {c: best.outputs.get(c) for c in problem.targets} if best else None,
            "errors": {c: float(e) for c, e in zip(problem.targets, best.r)} if best else None,
            "stage": best.stage if best else None, "folder": best.folder if best else None,
            "runs_3d": runs.count, "runs_3d_now": runs.ran, "reduced_answer": problem.values(search.path[-1][0]),
        }
        table.attrs["design"] = result
        write_csv(table, folder / "design.csv")
        write_atomic(folder / "design.json", json.dumps(result, indent=2) + "\n")
        plot_design(problem, table, search.grid, folder / "design.png")
    box = ", ".join(f"{k} in {lo:g}:{hi:g}" for k, lo, hi in zip(problem.keys, problem.lo, problem.hi))
    if stopped:
        raise Interrupted(f"design stopped by {stopped} after {runs.count} 3D runs; run it again to resume",
                          stopped, table=table)
    if status == "reached":
        return table
    model = "the 3D model" if three_d else "the reduced model"
    if best is None:
        failed = next((it for it in rows if it.stage != "reduced"), None)
        message = (f"the 3D run at the reduced model's answer ({_where(problem, rows[0 if not search.J.size else -1].x)}) "
                   f"failed: {failed.error if failed else 'no result'}; see {folder}/{failed.folder if failed else ''}"
                   "/log.txt, or narrow the --vary ranges")
    elif status == "budget":
        message = (f"the targets are not within {100 * problem.tol:g} % after {runs.count} 3D runs (--max-runs "
                   f"{max_runs}); nearest shape: {_shape(problem, best)} at {_where(problem, best.x)}"
                   f"{_at_bounds(problem, best.x)}; raise --max-runs or --tol, and run again to continue")
    else:
        message = (f"{model} cannot reach the targets within {box}: nearest reachable shape {_shape(problem, best)} "
                   f"at {_where(problem, best.x)}{_at_bounds(problem, best.x)}; widen the ranges, vary another key "
                   "or change the targets")
    raise TargetUnreachable(message, table, result)


def cmd_design(args: Any) -> int:
    """`hygromorph design` (cli.py): exit 0 reached, 2 bad input, 3 not reached (the nearest shape), 130 / 143 stopped."""
    from .sweep import SweepError

    out = Path(args.out)
    try:
        table = run_design(Path(args.scene), args.target, args.vary, out, quality=args.quality, overrides=args.set,
                           tol=args.tol, max_runs=args.max_runs, jobs=args.jobs, render=not args.no_pictures,
                           progress=not args.quiet)
    except TargetUnreachable as err:
        print(f"hygromorph: error: {err}", file=sys.stderr)
        print(f"table: {out}/design.csv, plot: {out}/design.png")
        return 3
    except Interrupted as err:
        print(f"hygromorph: {err}", file=sys.stderr)
        return 130 if err.signal == "SIGINT" else 143
    except SweepError as err:  # the folder is busy
        print(f"hygromorph: error: {err}", file=sys.stderr)
        return 1
    result = table.attrs["design"]
    answer = ", ".join(f"{k} = {v:.6g}" for k, v in result["answer"].items())
    shape = ", ".join(f"{c} = {v:.5g} ({100 * result['errors'][c]:+.2f} %)" for c, v in result["outputs"].items())
    runs = (f"{result['runs_3d']} 3D runs ({result['runs_3d_now']} run now)" if result["runs_3d"]
            else "the reduced model only (no 3D run)")
    print(f"design: {answer}; {shape}; {runs}")
    print(f"table: {out}/design.csv, plot: {out}/design.png")
    return 0
