"""Benchmark: where a steady solve spends its time, on mesh ladders of the paper's scenes.

`make bench` (python -m hygromorph.bench --out bench) runs, one at a time so that wall times are
not disturbed, a ladder of meshes (P2 and P3) on Figs. 3(a), 3(b) and 5(a), and P2 runs for
memory at several hundred thousand dofs (a gentle bend of Fig. 3(a)'s strip, one load step).
Every level is a sweep point (sweep.py): its own folder named by the hash of its resolved scene,
resumable, never computed twice; rerun the command to go on. `--ladder coupled` is the transient
ladder of issue 25 (COUPLED below); its tables are described in bench_coupled.py.

Writes bench/results.csv, one row per level, measured at the level the answer is computed on
(the final mesh of a nested run):
  dofs, nnz                    unknowns and stored nonzeros of the tangent (upper triangle)
  assembly_s                   one tangent assembly (moduli at the quadrature points + varf)
  factorization_s              one MUMPS factorisation + solve (the first solve with a tangent)
  residual_s                   one residual evaluation (kinematics, stresses, assembly of R)
  assembly_over_factorization  assembly_s / factorization_s
  newton_path, newton_final    Newton iterations on the load path's mesh and on the final one
  load_steps                   accepted load steps
  cpu_s, wall_s                FreeFEM's CPU time; wall time of the run measured by the driver
                               (meshing and outputs included; with other jobs on the machine the
                               wall time exceeds the CPU time)
  time_per_newton_s            (assembly + factorisation + residuals) per iteration, final level
  peak_rss_mb, mb_per_kdof     peak resident memory of the FreeFEM process, and per 1000 dofs
The split times are FreeFEM's CPU seconds (clock()); FreeFem++ is sequential, so they match the
wall clock of an unloaded machine. bench/scaling.png: time per Newton iteration and total wall
time against dofs, with the exponent of a least-squares power law per element order.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .bench_coupled import coupled_table, format_coupled, format_lag, lag_table
from .outdir import user_path
from .scene import load_scene_file
from .schema import SceneError
from .sweep import FolderLock, ProgressLine, plan, run_points, save_figure, write_csv

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "cases"


@dataclass(frozen=True)
class Level:
    """One benchmark run: a scene (cases/SCENE.toml) on one mesh (elements along, across, per layer;
    refine) or at a quality preset, with scene overrides (KEY=VALUE) when the level measures
    something other than the scene itself."""

    scene: str
    order: int = 3
    length: int = 0
    width: int = 0
    layers: int = 0
    refine: int = 1
    overrides: tuple[str, ...] = ()
    tag: str = ""      # names what the overrides change, in the table
    path: tuple[int, int] = (0, 0)  # elements along and across the load path's mesh (0: this mesh)
    quality: str = ""  # a mesh.quality preset instead of the sizes above

    @property
    def mesh(self) -> str:
        if self.quality:
            return self.quality
        text = f"{self.length}x{self.width}x({self.layers}+{self.layers})"
        if self.path != (0, 0):
            text += f" path {self.path[0]}x{self.path[1]}"
        return text + (f" split {self.refine}" if self.refine > 1 else "")

    @property
    def label(self) -> str:
        return self.scene + (f" {self.tag}" if self.tag else "")

    def settings(self) -> dict[str, Any]:
        if self.quality:
            return {"mesh.quality": self.quality}
        return {"mesh.quality": "custom", "mesh.order": self.order, "mesh.elements_length": self.length,
                "mesh.elements_width": self.width, "mesh.elements_top": self.layers,
                "mesh.elements_bottom": self.layers, "mesh.refine": self.refine,
                "mesh.path_elements_length": self.path[0], "mesh.path_elements_width": self.path[1]}


# Memory at several hundred thousand dofs: Fig. 3(a)'s strip with a 40 times smaller target
# stretch (lambda_par = 1.001, a gentle bend), solved in one load step, so that the run is a few
# Newton iterations on 459k P2 dofs (500 x 8 x (2 + 2): elements of 0.1 x 0.125 x 0.05 mm on the
# 1 mm wide strip) rather than a load path.
GENTLE = ("load.lambda_par=1.001", "solver.initial_step=1.0", "solver.max_step=1.0")
# Standard's uniform mesh on every paper scene (the preset itself grades the barrels fig3c and
# fig4a since 23 Dec): its load path on draft's mesh, one full-load solve on its own (Newton
# iterations on each reported separately).
NESTED = tuple(Level(scene, 3, 40, 4, 1, path=(20, 2), tag="standard")
               for scene in ("fig3a", "fig3b", "fig3c", "fig4a", "fig4b", "fig4c", "fig5a", "fig5b"))
# The same levels started on the load path from the flat strip (solver.start = "path", the
# default before 18 Dec) beside the default start from the reduced model's shape.
NESTED_PATH = tuple(Level(scene, 3, 40, 4, 1, path=(20, 2), overrides=('solver.start="path"',), tag="standard path")
                    for scene in ("fig3a", "fig3b", "fig3c", "fig4a", "fig4b", "fig4c", "fig5a", "fig5b"))
# What the predictor saves, scene by scene, at the quality its target names (`make bench
# LADDER=start`): the standard preset as it resolves today (scene-aware: the barrels fig3c and
# fig4a on 40 x 8 graded towards the clamp), from the reduced model's shape (the default) and from
# the load path.
START = tuple(Level(scene, quality="standard", overrides=overrides, tag=tag)
              for overrides, tag in (((), "reduced start"), (('solver.start="path"',), "path start"))
              for scene in ("fig3a", "fig3b", "fig3c", "fig4a", "fig4b", "fig4c", "fig5a", "fig5b"))
# The fine preset of the same scenes, as it resolves today (scene-aware; its load path on
# standard's mesh): whether the full-load iterations on the final mesh grow with it. Not in the
# paper ladder (about an hour on this machine).
FINE = tuple(Level(scene, quality="fine", tag="fine")
             for scene in ("fig3a", "fig3b", "fig3c", "fig4a", "fig4b", "fig4c", "fig5a", "fig5b"))
# Modified Newton (solver.chord = 1: keep the factorisation while the residual falls fast) beside
# the same levels with a new tangent every iteration.
CHORD = (Level("fig3b", 3, 40, 4, 1, overrides=("solver.chord=1",), tag="chord"),
         Level("fig5a", 3, 20, 2, 1, overrides=("solver.chord=1",), tag="chord"))
# Smallest first within each scene, so that an interrupted benchmark has the cheap levels.
LADDER: tuple[Level, ...] = (
    Level("fig3a", 3, 20, 2, 1), Level("fig3a", 3, 40, 4, 1), Level("fig3a", 3, 40, 4, 2), Level("fig3a", 2, 40, 4, 1),
    Level("fig3b", 3, 20, 2, 1), Level("fig3b", 3, 40, 4, 1), Level("fig3b", 2, 40, 4, 1),
    Level("fig5a", 3, 20, 2, 1),
    *NESTED, *NESTED_PATH, *CHORD,
    Level("fig3a", 2, 125, 8, 2, overrides=GENTLE, tag="gentle"), Level("fig3a", 2, 500, 8, 2, overrides=GENTLE, tag="gentle"),
)
QUICK: tuple[Level, ...] = (Level("fig3a", 3, 10, 2, 1), Level("fig3a", 2, 10, 2, 1),
                            Level("fig3a", 2, 40, 4, 1, overrides=GENTLE, tag="gentle"))
# The levels of 60k dofs and more, where issue 7 asks for an assembly no slower than a
# factorisation: the paper ladder's 61k P3 level and its two P2 memory levels, and a P3 gentle
# bend on twice the elements along the strip (118k dofs), so that the ratio can be measured on a
# given day without the whole ladder (about an hour on 2 cores).
LARGE: tuple[Level, ...] = (Level("fig3a", 3, 40, 4, 2), Level("fig3a", 3, 80, 4, 2, overrides=GENTLE, tag="gentle"),
                            Level("fig3a", 2, 125, 8, 2, overrides=GENTLE, tag="gentle"),
                            Level("fig3a", 2, 500, 8, 2, overrides=GENTLE, tag="gentle"))


def coupled(scene: str, quality: str, scheme: str, *overrides: str, tag: str = "") -> Level:
    """A transient level at a quality preset with solver.time_scheme = scheme ("" for the quasi-static mode)."""
    settings = (f'solver.time_scheme="{scheme}"',) if scheme else ()
    return Level(scene, quality=quality, overrides=(*settings, *overrides), tag=" ".join(filter(None, (tag, scheme))))


# Issue 25's transient cost (`make bench LADDER=coupled`, bench_coupled.py): slow-wetting and the
# coupled hard cases at draft; Figs. 6 and 7 forced into the coupled mode with Table 1's
# D = 1e-5 m^2/s (auto would go quasi-static) at draft and standard; each with both schemes. Beside
# them, slow-wetting in the quasi-static mode (load steps of at most 5 % of the ramp, so that its
# tip can be interpolated in time), against which the coupled run's lag is measured; Figs. 6 and 7
# at draft as auto runs them (quasi-static, the cost the coupled mode is compared with) and with
# those load steps (their lag); and a reference in time (BDF2 at time tolerance 1e-5, to t = 10 s)
# for the draft slow-wetting rows.
# Cheap levels first, then the standard ones that meet a target, then the rest.
COUPLED_MODE = 'solver.transient_mode="coupled"'
QUASI_STATIC = ('solver.transient_mode="quasi-static"', "solver.max_step=0.05")
TIME_REFERENCE = ("solver.time_tolerance=1e-5", "load.end_time=10.0")
COUPLED: tuple[Level, ...] = (
    *(coupled("slow-wetting", "draft", s) for s in ("bdf2", "bdf1")),
    coupled("slow-wetting", "draft", "", *QUASI_STATIC, tag="quasi-static"),
    *(coupled(f"hard/{c}", "draft", s) for c in ("step", "diffusion-slow") for s in ("bdf2", "bdf1")),
    *(coupled(f, "draft", s, COUPLED_MODE, tag="coupled") for f in ("fig6", "fig7") for s in ("bdf2", "bdf1")),
    *(coupled(f, "draft", "", tag="auto") for f in ("fig6", "fig7")),
    *(coupled(f, "draft", "", *QUASI_STATIC, tag="quasi-static") for f in ("fig6", "fig7")),
    coupled("slow-wetting", "draft", "bdf2", *TIME_REFERENCE, tag="reference"),
    # error against cost per scheme: the time tolerance a quarter of the default and four times it
    *(coupled("slow-wetting", "draft", s, f"solver.time_tolerance={t}", tag=f"tolerance {t:g}")
      for s in ("bdf2", "bdf1") for t in (4e-3, 2.5e-4)),
    *(coupled(f, "standard", "bdf2", COUPLED_MODE, tag="coupled") for f in ("fig6", "fig7")),
    coupled("slow-wetting", "standard", "bdf2"),
    coupled("slow-wetting", "standard", "", *QUASI_STATIC, tag="quasi-static"),
    coupled("slow-wetting", "standard", "bdf1"),
    *(coupled(f, "standard", "bdf1", COUPLED_MODE, tag="coupled") for f in ("fig6", "fig7")),
)
LADDERS = {"paper": LADDER, "quick": QUICK, "standard": NESTED, "start": START, "fine": FINE,
           "large": LARGE, "coupled": COUPLED}

COLUMNS = ("scene", "element", "mesh", "dofs", "nnz", "assembly_s", "factorization_s", "residual_s",
           "assembly_over_factorization", "newton_path", "newton_final", "load_steps", "rejected_steps", "cpu_s", "wall_s",
           "time_per_newton_s", "peak_rss_mb", "mb_per_kdof", "converged", "folder")


def bench_points(levels: tuple[Level, ...], overrides: list[str]) -> list[tuple[Level, Any]]:
    """(level, sweep point) pairs, scenes resolved and checked."""
    pairs = []
    for level in levels:
        raw = load_scene_file(CASES / f"{level.scene}.toml")
        (point,) = plan(raw, [level.settings()], [*level.overrides, *overrides], level.scene)
        pairs.append((level, point))
    return pairs


def _per(total: float, count: int) -> float:
    return total / count if count else math.nan


def level_row(level: Level, folder: Path) -> dict[str, Any] | None:
    """The results.csv row of a finished level (None while pending)."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    timings = summary.get("timings") or {}
    nested = bool(summary.get("nested"))
    t = timings.get("final" if nested else "path", {})
    assemblies = int(t.get("tangent_assemblies", 0))
    its = assemblies + int(t.get("chord_solves", 0))
    work = sum(float(t.get(k, 0.0)) for k in ("assembly_cpu_s", "factorization_cpu_s", "chord_solve_cpu_s", "residual_cpu_s"))
    try:
        rss = json.loads((folder / "point.json").read_text()).get("peak_rss_bytes")
    except (OSError, ValueError):
        rss = None
    dofs = int(summary.get("dofs", 0))
    assembly = _per(float(t.get("assembly_cpu_s", math.nan)), assemblies)
    factorization = _per(float(t.get("factorization_cpu_s", math.nan)), assemblies)
    peak_mb = rss / 2**20 if rss else math.nan
    return {
        "scene": level.label, "element": f"P{level.order}", "mesh": level.mesh, "dofs": dofs,
        "nnz": int(t.get("tangent_nnz", 0)), "assembly_s": assembly, "factorization_s": factorization,
        "residual_s": _per(float(t.get("residual_cpu_s", math.nan)), int(t.get("residual_evaluations", 0))),
        "assembly_over_factorization": assembly / factorization if factorization else math.nan,
        "newton_path": int(summary.get("newton_iterations_path", 0)),
        "newton_final": int(summary.get("newton_iterations_final", 0)),
        "load_steps": int(summary.get("load_steps", 0)), "rejected_steps": int(summary.get("rejected_steps", 0)),
        "cpu_s": float(summary.get("cpu_s", math.nan)), "wall_s": float(summary.get("wall_s", math.nan)),
        "time_per_newton_s": _per(work, its),
        "peak_rss_mb": peak_mb, "mb_per_kdof": peak_mb / (dofs / 1000.) if dofs else math.nan,
        "converged": bool(summary.get("converged")), "folder": folder.name,
    }


def results_table(pairs: list[tuple[Level, Any]], out: Path) -> pd.DataFrame:
    rows = [row for level, point in pairs if (row := level_row(level, out / point.folder)) is not None]
    return pd.DataFrame(rows, columns=list(COLUMNS))


def power_law(dofs: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """(exponent, prefactor) of the least-squares fit values = prefactor * dofs^exponent."""
    ok = (dofs > 0) & np.isfinite(values) & (values > 0)
    if ok.sum() < 2:
        return math.nan, math.nan
    slope, intercept = np.polyfit(np.log(dofs[ok]), np.log(values[ok]), 1)
    return float(slope), float(math.exp(intercept))


def plot_scaling(table: pd.DataFrame, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    done = table[table["converged"]]
    for ax, column, label in ((axes[0], "time_per_newton_s", "time per Newton iteration (s)"),
                              (axes[1], "wall_s", "total wall time (s)")):
        for element, marker in (("P2", "o"), ("P3", "s")):
            part = done[done["element"] == element]
            if part.empty:
                continue
            x, y = part["dofs"].to_numpy(float), part[column].to_numpy(float)
            exponent, prefactor = power_law(x, y)
            ax.loglog(x, y, marker, label=f"{element}" + ("" if math.isnan(exponent) else f": ~ dofs^{exponent:.2f}"))
            if not math.isnan(exponent):
                xs = np.geomspace(x.min(), x.max(), 20)
                ax.loglog(xs, prefactor * xs ** exponent, "--", lw=0.8, color=ax.lines[-1].get_color())
            for xi, yi, scene in zip(x, y, part["scene"]):
                ax.annotate(scene, (xi, yi), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlabel("dofs")
        ax.set_ylabel(label)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


def machine() -> str:
    return f"{platform.node()}, {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}"


def run_bench(out: Path, ladder: str = "paper", overrides: list[str] | None = None, force: bool = False,
              progress: bool = True) -> pd.DataFrame:
    if ladder not in LADDERS:
        raise SceneError("--ladder", f"unknown ladder {ladder!r}", "one of " + ", ".join(LADDERS))
    pairs = bench_points(LADDERS[ladder], list(overrides or []))
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out):
        line = ProgressLine(len({p.hash for _, p in pairs}), enabled=progress, label="bench")
        run_points([p for _, p in pairs], out, jobs=1, force=force, render=False, progress=line)
        if ladder == "coupled":
            table = coupled_table(pairs, out)
            write_csv(table, out / "results.csv")
            write_csv(lag_table(pairs, out), out / "lag.csv")
            return table
        table = results_table(pairs, out)
        write_csv(table, out / "results.csv")
        plot_scaling(table, out / "scaling.png", f"hygromorph bench ({ladder}), {date.today()}, {machine()}")
    return table


def format_table(table: pd.DataFrame) -> str:
    shown = table.drop(columns=["folder"]).copy()
    for column in ("assembly_s", "factorization_s", "residual_s", "cpu_s", "wall_s", "time_per_newton_s"):
        shown[column] = shown[column].map(lambda v: f"{v:.3g}")
    for column in ("assembly_over_factorization", "peak_rss_mb", "mb_per_kdof"):
        shown[column] = shown[column].map(lambda v: f"{v:.3g}")
    return shown.to_string(index=False)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hygromorph.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=user_path, default="bench", help="output folder (point folders, results.csv, scaling.png)")
    parser.add_argument("--ladder", default="paper", choices=tuple(LADDERS), help="which mesh ladder")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override for every level")
    parser.add_argument("--force", action="store_true", help="run the levels again")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    args = parser.parse_args(argv)
    try:
        table = run_bench(Path(args.out), args.ladder, args.set, args.force, not args.quiet)
    except SceneError as err:
        print(f"hygromorph bench: error: {err}", file=sys.stderr)
        return 2
    print(f"# {date.today()}, {machine()}")
    if args.ladder == "coupled":
        out = Path(args.out)
        print(format_coupled(table))
        print(format_lag(pd.read_csv(out / "lag.csv")))
        print(f"results: {out / 'results.csv'}, {out / 'lag.csv'}")
    else:
        print(format_table(table))
        print(f"results: {Path(args.out) / 'results.csv'}, {Path(args.out) / 'scaling.png'}")
    return 0 if table["converged"].all() and len(table) == len(LADDERS[args.ladder]) else 1


if __name__ == "__main__":
    sys.exit(main())
