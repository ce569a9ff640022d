"""Inverse design (hygromorph.design): design.csv's table, design.png and the texts of the
nearest shape."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .correct import Iterate, worst
from .problem import OUTPUTS, Problem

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

    from ..sweep import save_figure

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
