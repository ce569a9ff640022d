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
import json
import sys
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from ..errors import HygromorphError, Interrupted  # noqa: F401  (re-exported, as the names below)
from ..scene import apply_overrides, load_scene_file, resolve, set_dotted  # noqa: F401
from ..schema import SceneError
# problem.py: the outputs, the constants, the problem and its arguments; search.py: the reduced
# model's search; correct.py: the 3D runs; report.py: design.csv, design.png and the nearest shape
from .problem import (ALIASES, DEFAULT_MAX_RUNS, DIGITS, GRID, MIN_STEP, OUTPUTS, REDUCED_OUTPUTS, STARTS,  # noqa: F401
                      PathLike, Problem, TargetUnreachable, make_problem, output_column, parse_targets, parse_vary)
from .search import (ReducedSearch, bounded_step, cost, jacobian, levenberg_marquardt, outputs_of,  # noqa: F401
                     reduced_outputs, search_reduced)
from .correct import Iterate, Runs3D, _Stopped, _where, correct_3d, worst  # noqa: F401
from .report import _at_bounds, _shape, design_table, plot_design  # noqa: F401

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
    from ..outdir import prepare_output, user_path, write_atomic
    from ..sweep import FolderLock, write_csv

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
    from ..sweep import SweepError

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
